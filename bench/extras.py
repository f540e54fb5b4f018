"""Which of a bench script's variants can run here. A variant that needs an optional extra
(OpenVINO, ONNX Runtime, Ray) runs where the extra is installed and is named as skipped
elsewhere, so that one missing package never stops the rest of a measurement."""

from __future__ import annotations

import importlib.util
from typing import Iterable, Mapping


def installed(module: str) -> bool:
    """Whether ``module`` can be imported, found without importing it."""
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):  # a missing parent package, or a module hidden in sys.modules
        return False


def runnable(variants: Iterable[str], needs: Mapping[str, str]) -> tuple[list[str], list[str]]:
    """``variants`` split into those that can run and those skipped, in order; ``needs`` maps a
    variant to the module it imports (variants not in it need nothing). Prints one line naming
    the skipped ones and what each needs."""
    run, skipped = [], []
    for variant in variants:
        module = needs.get(variant)
        (run if module is None or installed(module) else skipped).append(variant)
    if skipped:
        print("skipped, extra not installed: "
              + ", ".join(f"{v} (needs {needs[v]})" for v in skipped), flush=True)
    return run, skipped
