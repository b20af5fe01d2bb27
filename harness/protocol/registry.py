"""Name → lazy ``"module:attr"`` registry for methods and suites (DESIGN.md §3), with plugins.

Listing names imports nothing; ``load`` imports one entry; an unknown name fails with the closest
names. There are no import side effects and no name rewriting: every built-in entry is written out
here. Installed packages add entries through entry points in the groups ``harness.methods`` and
``harness.suites`` (``[project.entry-points."harness.methods"] my-policy = "my_policy:MyPolicy"``);
a plugin's details (summary, guidance, options, critic) are read from its class the first time they
are needed, and a plugin that fails to import, or names something that is not a method / suite, is
a one-line error naming its package. The harness names no plugin anywhere: a plugin method gets the
same matched protocol, keys and fingerprint as a built-in one (docs/extending.md).
"""
from __future__ import annotations

import difflib
import importlib
from dataclasses import dataclass, replace


class UnknownName(ValueError):
    """An unknown method or suite name; the message lists the closest names."""


class PluginError(ImportError):
    """A plugin entry point that cannot be used; the message names its package."""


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
    plugin: str | None = None  # the distribution that provides a plugin entry ("name version")
    resolved: bool = True  # False for a plugin entry whose class has not been read yet

    @property
    def display(self) -> str:
        return self.label or self.name


def _import(target: str):
    module_name, _, attr = target.partition(":")
    return getattr(importlib.import_module(module_name), attr)


class Registry:
    def __init__(self, kind: str, entries: list[Entry], group: str | None = None):
        self.kind = kind
        self.group = group
        self._builtin = {e.name: e for e in entries}
        self._plugins: dict[str, Entry] | None = None  # read from entry points on first use

    # ---- plugins -------------------------------------------------------------------------------------
    def _plugin_entries(self) -> dict[str, Entry]:
        if self._plugins is None:
            from importlib import metadata

            self._plugins = {}
            if self.group:
                for ep in metadata.entry_points(group=self.group):
                    if ep.name in self._builtin or ep.name in self._plugins:
                        continue  # built-ins win; the first installed plugin of a name wins
                    dist = getattr(ep, "dist", None)
                    who = f"{dist.metadata['Name']} {dist.version}" if dist is not None else ep.value
                    self._plugins[ep.name] = Entry(ep.name, ep.value, f"(plugin from {who})", plugin=who,
                                                   resolved=False)
        return self._plugins

    def _all(self) -> dict[str, Entry]:
        return self._builtin | self._plugin_entries()

    def _resolve(self, entry: Entry) -> Entry:
        """A plugin entry with the details its class declares (imports it once)."""
        if entry.resolved:
            return entry
        cls = self._load_plugin(entry)
        doc = (cls.__doc__ or "").strip().splitlines()
        fields = {"summary": f"{doc[0] if doc else cls.__name__} (plugin from {entry.plugin})", "resolved": True}
        if self.kind == "method":
            opts = getattr(cls, "Options", None)
            fields |= {"guidance": getattr(cls, "guidance", None), "label": getattr(cls, "label", "") or "",
                       "options": f"{opts.__module__}:{opts.__qualname__}" if opts is not None else None,
                       "critic": getattr(cls, "critic_module", None)}
        resolved = replace(entry, **fields)
        self._plugins[entry.name] = resolved
        return resolved

    def _load_plugin(self, entry: Entry):
        from methods.base import Method
        from suites.base import Suite

        base = Method if self.kind == "method" else Suite
        try:
            obj = _import(entry.target)
        except Exception as exc:  # whatever a broken plugin raises on import, named in one line
            raise PluginError(f"{self.kind} plugin {entry.name!r} from {entry.plugin} failed to import "
                              f"{entry.target}: {type(exc).__name__}: {exc}") from exc
        if not (isinstance(obj, type) and issubclass(obj, base)):
            raise PluginError(f"{self.kind} plugin {entry.name!r} from {entry.plugin}: {entry.target} is not a "
                              f"subclass of {base.__module__}.{base.__name__}")
        return obj

    # ---- the registry --------------------------------------------------------------------------------
    def names(self) -> list[str]:
        return list(self._all())

    def entries(self, resolve: bool = False) -> list[Entry]:
        """Every entry, built-ins first; ``resolve`` reads each plugin's details from its class."""
        out = list(self._all().values())
        return [self._resolve(e) for e in out] if resolve else out

    def entry(self, name: str) -> Entry:
        entries = self._all()
        if name not in entries:
            close = difflib.get_close_matches(name, entries, n=3, cutoff=0.4)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise UnknownName(f"unknown {self.kind} {name!r}{hint} (known: {', '.join(entries)})")
        return self._resolve(entries[name])

    def load(self, name: str):
        """Import and return the registered object (a class)."""
        entry = self.entry(name)
        if entry.plugin:
            return self._load_plugin(entry)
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
        return _import(entry.options) if entry.options else None

    def critic_module(self, name: str):
        """The critic module of method ``name``; a one-line error when it has no critic."""
        entry = self.entry(name)
        if not entry.critic:
            raise UnknownName(f"method {name!r} has no codebook critic (methods with one: "
                              f"{', '.join(e.name for e in self.entries(resolve=True) if e.critic)})")
        return importlib.import_module(entry.critic)

    def __contains__(self, name: str) -> bool:
        return name in self._all()


METHODS = Registry(
    "method",
    [
        Entry("vqactflow", "methods.vqactflow.policy:VQActFlow",
              "VQ-VAE action tokens + variational flow matching on a DiT, CFG on logits", guidance="logits",
              critic="methods.vqactflow.critic", options="methods.vqactflow.options:VQActFlowOptions",
              label="VQActFlow"),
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
    group="harness.methods",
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
        Entry("libero-goal", "suites.libero:LiberoGoal",
              "LIBERO-Goal: 10 tasks in one scene, the instruction decides (50 fixed init states per task)",
              extra="libero"),
        Entry("libero-90", "suites.libero:Libero90", "LIBERO-90: 90 tasks in 20 scenes, wrong_task within a scene",
              extra="libero"),
        Entry("libero-10", "suites.libero:Libero10", "LIBERO-10 (Long): 10 two-step tasks in 9 scenes", extra="libero"),
        Entry("libero-spatial", "suites.libero:LiberoSpatial", "LIBERO-Spatial: one bowl in ten layouts",
              extra="libero"),
        Entry("libero-object", "suites.libero:LiberoObject", "LIBERO-Object: one of seven objects into the basket",
              extra="libero"),
        Entry("robosuite-pick4", "suites.robosuite_suites:RobosuitePick4",
              "robosuite PickPlace, 4 objects in one bin, the instruction names the target (the paper's G1)",
              extra="robosuite"),
        Entry("robosuite-bimanual", "suites.robosuite_suites:RobosuiteBimanual",
              "robosuite two-arm tasks: lift the pot, hammer handover, peg in hole (the paper's ALOHA)",
              extra="robosuite"),
    ],
    group="harness.suites",
)


def make_suite(name: str):
    """Instantiate a registered suite (cheap: simulators load when an env is made). ``<suite>@<selector>``
    is that suite restricted to some of its tasks (``Suite.subset``: ``@covered`` or ``@id+id``)."""
    base, _, selector = name.partition("@")
    suite = SUITES.load(base)()
    return suite.subset(selector) if selector else suite
