"""The costs file of a ``bench/gpu_check.sh`` run, and its latency ratios against the paper's Table V.

    python bench/gpu_costs.py --results results/gpu-check --device cuda [--out costs.json]

Reads what the check wrote under ``--results``: ``bench/latency-paper-<device>-*.csv`` (``harness bench
latency``), the VQActFlow training's ``summary.json`` (seconds per step) and its tokenizer's
``report.json``. Prints measured vs paper ratios (CFG, critic, both, each over unguided) and writes a
JSON in the layout of ``harness/specs/costs/gpu-default.json``: what was measured replaces the default
(the other methods' training costs are the measured VQActFlow step times the default file's ratio to
it), the critic's per-step cost keeps the default, and ``source`` says which is which.
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

PAPER_MS = {"unguided": 155.2, "cfg": 288.9, "critic": 216.7, "cfg+critic": 350.2}  # Table V, RTX 5090


def _latency(results: Path, device: str) -> dict[str, dict[str, float]]:
    out = {}
    for autocast in ("none", "bf16"):
        p = results / "bench" / f"latency-paper-{device.replace(':', '')}-{autocast}-b1.csv"
        if device == "cpu" and autocast == "none":
            p = results / "bench" / "latency-paper.csv"
        if p.exists():
            with p.open(newline="") as f:
                out[autocast] = {r["config"]: float(r["median_ms"]) for r in csv.DictReader(f)}
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", required=True)
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--out", help="costs JSON to write")
    a = ap.parse_args(argv)
    from harness.scale.plans import DEFAULT_COSTS

    root = Path(a.results)
    lat = _latency(root, a.device)
    if "none" not in lat:
        sys.exit(f"gpu_costs: no fp32 latency CSV for {a.device} under {root / 'bench'}: run bench/gpu_check.sh first")
    print("| setting | paper ms | paper ratio | " + " | ".join(f"ours {k} ms | ours {k} ratio" for k in lat) + " |")
    print("|---|---|---|" + "---|---|" * len(lat))
    for g, ms in PAPER_MS.items():
        cells = [f"{lat[k][g]:.1f} | {lat[k][g] / lat[k]['unguided']:.2f}x" for k in lat]
        print(f"| {g} | {ms:.1f} | {ms / PAPER_MS['unguided']:.2f}x | " + " | ".join(cells) + " |")
    costs = json.loads(DEFAULT_COSTS.read_text())
    measured = [f"chunk_ms: harness bench latency --preset paper --device {a.device} (fp32, batch 1)"]
    costs["chunk_ms"] = lat["none"]
    runs = sorted(root.glob("runs/*/vqactflow/*/summary.json"))
    if runs:
        s = json.loads(runs[-1].read_text())
        per, base = s["train_s"] / s["step"], costs["train_s_per_step"]["vqactflow"]
        # the other methods keep the default file's ratio to VQActFlow (Discrete Policy: the same DiT, 1:1)
        costs["train_s_per_step"] = {m: per * v / base for m, v in costs["train_s_per_step"].items()}
        measured.append(f"train_s_per_step.vqactflow: {s['step']} paper-preset steps in {s['train_s']:.0f} s "
                        f"(the other methods scaled by the default file's ratios to it)")
        print(f"training: {s['train_s'] / s['step'] * 1e3:.1f} ms per step (batch 256, paper preset) over {s['step']} steps")
    for rep in sorted(root.glob("tokenizers/*/*/report.json"))[-1:]:
        r = json.loads(rep.read_text())
        steps = json.loads((rep.parent / "config.json").read_text())["tokenizer"]["steps"]
        costs["tokenizer_s_per_step"] = r["train_s"] / steps
        measured.append(f"tokenizer_s_per_step: {steps} steps in {r['train_s']:.0f} s")
    costs["source"] = (f"measured by bench/gpu_check.sh: {'; '.join(measured)}. Assumed (harness/specs/costs/"
                       f"gpu-default.json): the critic's per-step cost and the methods' ratios to VQActFlow.")
    try:
        import torch

        costs["device"] = torch.cuda.get_device_name(0) if a.device.startswith("cuda") else a.device
    except Exception:  # noqa: BLE001 - the device name is informative only
        costs["device"] = a.device
    if a.out:
        Path(a.out).write_text(json.dumps(costs, indent=2) + "\n")
        print(f"written: {a.out}")


if __name__ == "__main__":
    main()
