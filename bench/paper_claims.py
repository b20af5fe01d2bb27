"""One verdict per claim of the paper, from the episode rows of a results root (docs/results.md).

    .venv/bin/python bench/paper_claims.py --suite metaworld-goal [--results results]

Reads the cells of a reproduction (e.g. `harness reproduce --plan cpu-powered`) and prints, for each
claim, the paired comparisons (`harness compare`) or statistics that decide it, and whether the CPU
suite reproduces the claim's direction: "reproduced" (the paired 95 % interval excludes 0 in the
claimed direction), "opposite" (it excludes 0 the other way), or "not resolved".

(a) CFG lifts VQActFlow on a language-needed suite and cuts wrong-task outcomes;
(b) VQActFlow >= Discrete Policy at matched w;
(c) the critic adds on top of CFG;
(d) the VQ decoders are smoother than CFM (peak jerk);
(e) the codebook-size ablation has an interior optimum.
"""
from __future__ import annotations

import argparse

import numpy as np


def verdict(res: dict, claimed: int = 1) -> str:
    """claimed = +1: B > A is the claim."""
    lo, hi = res["lo"], res["hi"]
    if lo > 0:
        return "reproduced" if claimed > 0 else "opposite"
    if hi < 0:
        return "opposite" if claimed > 0 else "reproduced"
    return "not resolved"


def main() -> None:
    from harness.paper_tables import Selector, main_K, select, suite_task_ids
    from harness.stats import paired
    from harness.store import results_root
    from harness.tables import collect, summarise

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--suite", default="metaworld-goal")
    ap.add_argument("--results")
    ap.add_argument("--language-tasks", default="pick-place,plate-slide,plate-slide-side,faucet-open,faucet-close",
                    help="the tasks where the instruction decides success (docs/suites-metaworld.md)")
    args = ap.parse_args()
    root = results_root(args.results)
    cells = collect(root, args.suite)
    K = main_K(cells)
    tasks = suite_task_ids(args.suite, cells)
    lang = tuple(t for t in tasks if t in args.language_tasks.split(","))

    def cell(method, w=1.0, lam=0.0, step="eq11", k=None):
        c, _ = select(cells, Selector(method, w, lam, k, step), K)
        return c if c is not None and summarise(c, tasks).ok else None

    def cmp(a, b, on=tasks):
        oa, ob = a.outcomes(on), b.outcomes(on)
        if oa.shape != ob.shape:
            return None
        return paired(oa, ob)

    def line(name, a, b, res, claimed=1):
        if res is None:
            return f"  {name}: not comparable (different seeds or episodes)"
        return (f"  {name}: B - A = {100 * res['diff']:+.1f} [{100 * res['lo']:+.1f}, {100 * res['hi']:+.1f}], "
                f"P(B > A) = {res['p_improve']:.2f} -> {verdict(res, claimed)}")

    def rate(c, outcome, on):
        rows = [r for r in c.rows if r["task"] in on]
        return sum(r["outcome"] == outcome for r in rows) / max(1, len(rows))

    print(f"## Paper claims on {args.suite} (results root {root}; K = {K}; language-needed tasks: {', '.join(lang)})\n")
    # (a)
    base = cell("vqactflow")
    ws = sorted({c.cfg_weight for c in cells if c.method == "vqactflow" and c.critic_lambda == 0 and c.cfg_weight > 1})
    print("(a) CFG lifts VQActFlow and cuts wrong-task outcomes (B = VQActFlow at w, A = VQActFlow at w = 1)")
    if base is None or not ws:
        print("  missing: run `harness sweep cfg --suite %s`" % args.suite)
    for w in ws:
        b = cell("vqactflow", w)
        if b is None:
            continue
        print(line(f"w = {w:g}, all tasks", base, b, cmp(base, b)))
        print(line(f"w = {w:g}, language-needed tasks", base, b, cmp(base, b, lang)))
        print(f"    wrong_task on the language-needed tasks: {100 * rate(base, 'wrong_task', lang):.1f} % at w = 1 -> "
              f"{100 * rate(b, 'wrong_task', lang):.1f} % at w = {w:g}")
    # (b)
    print("\n(b) VQActFlow >= Discrete Policy at matched w (B = VQActFlow, A = Discrete Policy)")
    for w in [1.0] + ws:
        a, b = cell("discrete_policy", w), cell("vqactflow", w)
        if a is not None and b is not None:
            print(line(f"w = {w:g}", a, b, cmp(a, b)))
    # (c)
    print("\n(c) the critic adds on top of CFG (B = with the critic, A = the same w without)")
    for c in sorted((c for c in cells if c.method == "vqactflow" and c.critic_lambda > 0),
                    key=lambda c: (c.cfg_weight, c.critic_step, c.critic_lambda)):
        a = cell("vqactflow", c.cfg_weight)
        if a is not None and summarise(c, tasks).ok:
            print(line(f"w = {c.cfg_weight:g}, λ = {c.critic_lambda:g} ({c.critic_step})", a, c, cmp(a, c)))
    # (d)
    print("\n(d) VQ decoders are smoother than CFM (peak jerk per episode, unguided)")
    cfm = cell("cfm")
    for m in ("vqactflow", "discrete_policy"):
        c = cell(m)
        if c is None or cfm is None:
            continue
        ja = np.array([float(r["peak_jerk"]) for r in cfm.rows if r["peak_jerk"] not in ("", "nan")])
        jb = np.array([float(r["peak_jerk"]) for r in c.rows if r["peak_jerk"] not in ("", "nan")])
        rng = np.random.default_rng(0)
        ratios = [np.median(rng.choice(ja, len(ja))) / np.median(rng.choice(jb, len(jb))) for _ in range(2000)]
        lo, hi = np.quantile(ratios, [0.025, 0.975])
        r = np.median(ja) / np.median(jb)
        v = "reproduced" if lo > 1 else ("opposite" if hi < 1 else "not resolved")
        print(f"  median peak jerk: CFM {np.median(ja):.3g}, {m} {np.median(jb):.3g}; CFM / {m} = {r:.2f} "
              f"[{lo:.2f}, {hi:.2f}] (bootstrap of the medians; the paper: ~50x) -> {v}")
    # (e)
    print("\n(e) the codebook-size ablation has an interior optimum (VQActFlow, w = 1)")
    ks = sorted({int(c.K) for c in cells if c.method == "vqactflow" and c.K and c.cfg_weight == 1 and c.critic_lambda == 0})
    sums = {k: summarise(cell("vqactflow", k=k), tasks) for k in ks if cell("vqactflow", k=k) is not None}
    for k, s in sums.items():
        print(f"  K = {k}: {100 * s.mean:.1f} [{100 * s.lo:.1f}, {100 * s.hi:.1f}]")
    if len(sums) >= 3:
        best = max(sums, key=lambda k: sums[k].mean)
        interior = best not in (min(sums), max(sums))
        ends = []
        for k in (min(sums), max(sums)):
            if k != best:
                res = cmp(cell("vqactflow", k=k), cell("vqactflow", k=best))
                ends.append((k, res))
                print(line(f"K = {best} vs K = {k}", None, None, res))
        resolved = interior and all(r is not None and r["lo"] > 0 for _, r in ends)
        print(f"  best K = {best} ({'interior' if interior else 'at an end'}) -> "
              + ("reproduced" if resolved else ("not resolved" if interior else "not reproduced (optimum at an end)")))


if __name__ == "__main__":
    main()
