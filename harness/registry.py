"""Name → lazy ``"module:attr"`` registry for methods and suites (DESIGN.md §3).

Listing names imports nothing; ``get`` imports one entry; an unknown name fails with the closest
names. There are no import side effects and no name rewriting: every entry is written out here.
"""
from __future__ import annotations

import difflib
import importlib
from dataclasses import dataclass


class UnknownName(ValueError):
    """An unknown method or suite name; the message lists the closest names."""


@dataclass(frozen=True)
class Entry:
    name: str
    target: str  # "package.module:attr"
    summary: str  # one line, shown by `harness methods` / `harness suites`
    extra: str | None = None  # pip extra that the entry needs, if any
    guidance: str | None = None  # methods only: "logits", "velocity", or None (no CFG)
    options: str | None = None  # methods only: "module:attr" of the [methods.<name>] options dataclass,
    #                             in a light module (no torch), so a config validates without the model
    critic: str | None = None  # methods only: the module of its codebook critic (Critic, ContrastiveData,
    #                            accuracy, NEGATIVES), when the method supports critic guidance
    label: str = ""  # display name in tables and figures (default: the name)

    @property
    def display(self) -> str:
        return self.label or self.name


class Registry:
    def __init__(self, kind: str, entries: list[Entry]):
        self.kind = kind
        self._entries = {e.name: e for e in entries}

    def names(self) -> list[str]:
        return list(self._entries)

    def entries(self) -> list[Entry]:
        return list(self._entries.values())

    def entry(self, name: str) -> Entry:
        if name not in self._entries:
            close = difflib.get_close_matches(name, self._entries, n=3, cutoff=0.4)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise UnknownName(f"unknown {self.kind} {name!r}{hint} (known: {', '.join(self._entries)})")
        return self._entries[name]

    def load(self, name: str):
        """Import and return the registered object (a class)."""
        entry = self.entry(name)
        module_name, attr = entry.target.split(":")
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:
            if entry.extra:
                raise ImportError(
                    f"{self.kind} {name!r} needs the '{entry.extra}' extra: "
                    f"pip install -c constraints-cpu.txt -e '.[{entry.extra}]' ({exc})"
                ) from exc
            raise
        obj = getattr(module, attr)
        if not isinstance(obj, type):
            raise TypeError(f"registry entry {entry.target} is not a class")
        return obj

    def options(self, name: str):
        """The options dataclass of method ``name`` (None when it takes no options)."""
        entry = self.entry(name)
        if not entry.options:
            return None
        module_name, attr = entry.options.split(":")
        return getattr(importlib.import_module(module_name), attr)

    def critic_module(self, name: str):
        """The critic module of method ``name``; a one-line ValueError when it has no critic."""
        entry = self.entry(name)
        if not entry.critic:
            raise UnknownName(f"method {name!r} has no codebook critic (methods with one: "
                              f"{', '.join(e.name for e in self.entries() if e.critic)})")
        return importlib.import_module(entry.critic)

    def __contains__(self, name: str) -> bool:
        return name in self._entries


METHODS = Registry(
    "method",
    [
        Entry("vqactflow", "methods.vqactflow.policy:VQActFlow",
              "VQ-VAE action tokens + variational flow matching on a DiT, CFG on logits", guidance="logits",
              critic="methods.vqactflow.critic", label="VQActFlow"),
        Entry("discrete_policy", "methods.discrete_policy.policy:DiscretePolicy",
              "same VQ-VAE and DiT, L2 regression toward codebook embeddings (flow matching), CFG on the velocity",
              guidance="velocity", options="methods.discrete_policy.options:DiscretePolicyOptions",
              label="Discrete Policy"),
        Entry("cfm", "methods.cfm.policy:CFM",
              "continuous flow matching on raw action chunks with the same DiT, CFG on the velocity",
              guidance="velocity", label="CFM"),
        Entry("vqbet", "methods.vqbet.policy:VQBeT",
              "VQ-BeT: residual VQ over chunks, GPT with code and offset heads (+ a language token)",
              options="methods.vqbet.options:VQBeTOptions", label="VQ-BeT"),
        Entry("mtact", "methods.mtact.policy:MTACT",
              "MT-ACT: CVAE transformer over chunks, language as FiLM and an encoder token",
              options="methods.mtact.options:MTACTOptions", label="MT-ACT"),
    ],
)

SUITES = Registry(
    "suite",
    [
        Entry("pointmass-goal", "suites.pointmass:PointmassGoal",
              "tiny numpy 2-D point mass: one start, four goals, the instruction names the goal"),
        Entry("metaworld-mt10", "suites.metaworld:MetaworldMT10",
              "Metaworld MT10, 39-d state, goal visible, one instruction per task", extra="metaworld"),
        Entry("metaworld-goal", "suites.metaworld:MetaworldGoal",
              "Metaworld language-needed suite: identical starts within a group, the instruction decides",
              extra="metaworld"),
    ],
)


def make_suite(name: str):
    """Instantiate a registered suite (cheap: simulators load when an env is made)."""
    return SUITES.load(name)()
