"""The `export` extra (onnx, onnxruntime, onnxscript): which of its modules are missing, said in one line.

`legged-cmorl export` and `legged-cmorl bench export` ask before they start, so a core install without the extra
gets one sentence naming it instead of an ImportError traceback from deep inside torch.onnx.
"""

from __future__ import annotations

import importlib

EXPORT_MODULES = ("onnx", "onnxruntime", "onnxscript")


def missing_export_modules() -> list[str]:
    """The modules of the export extra that cannot be imported here."""
    missing = []
    for name in EXPORT_MODULES:
        try:
            importlib.import_module(name)
        except ImportError:
            missing.append(name)
    return missing


def missing_extra_message(command: str) -> str | None:
    """None when the extra is installed, else the one-line error `command` prints."""
    missing = missing_export_modules()
    if not missing:
        return None
    return (f"{command}: error: needs {', '.join(missing)}, which the 'export' extra installs: "
            f"pip install 'legged-cmorl[export]'")
