import subprocess
import sys

import pytest

from harness.protocol.registry import METHODS, SUITES, UnknownName


def test_listing_imports_nothing():
    code = ("import sys; from harness.protocol.registry import METHODS, SUITES; METHODS.names(); SUITES.entries();"
            "print(any(m.startswith(('methods.vqactflow', 'suites.metaworld', 'torch')) for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_unknown_names_suggest_closest():
    with pytest.raises(UnknownName, match="did you mean vqactflow"):
        METHODS.entry("vqactflo")
    with pytest.raises(UnknownName, match="metaworld-goal"):
        SUITES.entry("metaworld-gaol")


def test_five_methods_with_guidance_kinds():
    kinds = {e.name: e.guidance for e in METHODS.entries()}
    assert kinds == {"vqactflow": "logits", "discrete_policy": "velocity", "cfm": "velocity",
                     "vqbet": None, "mtact": None}


def test_entries_load_classes_whose_names_match():
    for name in ("vqactflow", "pointmass-goal"):
        reg = METHODS if name in METHODS else SUITES
        assert reg.load(name).name == name
