"""The importer's modules form a chain, not a cycle (issue 9: mapping, channels, dispatch).

Parsed from the source with ``ast`` (not imported), so a lazy import inside a function counts.
"""

from __future__ import annotations

import ast
from pathlib import Path

TELEMETRY = Path(__file__).resolve().parents[1] / "toolkit" / "telemetry"
#: module -> the import-side modules it may import (anything else of these is a layering error)
ALLOWED = {
    "import_mapping": set(),
    "import_channels": {"import_mapping"},
    "tabular": {"import_mapping", "import_channels"},
    "ros2": {"import_mapping", "import_channels"},
    "importer": {"import_mapping", "import_channels", "tabular", "ros2"},
}


def _imports(mod: str) -> set[str]:
    tree = ast.parse((TELEMETRY / f"{mod}.py").read_text())
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return {m.removeprefix("toolkit.telemetry.") for m in out if m.startswith("toolkit.telemetry.")}


def test_import_modules_form_a_chain():
    for mod, allowed in ALLOWED.items():
        side = _imports(mod) & set(ALLOWED)
        assert side <= allowed, f"{mod} imports {sorted(side - allowed)}"
