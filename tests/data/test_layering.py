"""The data layer stands below the simulated lab: importing it never imports ``tdcr_mdn.sim``."""

from __future__ import annotations

import subprocess
import sys

DATA_MODULES = ("split", "cleaning", "importer", "toy", "datamodule")


def test_data_does_not_import_sim() -> None:
    imports = "; ".join(f"import tdcr_mdn.data.{name}" for name in DATA_MODULES)
    check = "import sys; print(sorted(m for m in sys.modules if m.startswith('tdcr_mdn.sim')))"
    out = subprocess.run(
        [sys.executable, "-c", f"{imports}; {check}"], capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "[]"
