"""`perception/` works without the simulator: no import of mujoco or of the env registration."""

from __future__ import annotations

import subprocess
import sys


def test_perception_imports_neither_mujoco_nor_the_env() -> None:
    code = (
        "import sys\n"
        "import perception.data, perception.evaluate, perception.labels, perception.metrics\n"
        "import perception.picking, perception.picking_eval, perception.pipeline, perception.preprocess\n"
        "import perception.segment, perception.train, perception.validate, perception.models\n"
        "print(sorted(m for m in ('mujoco', 'gymnasium', 'safflower_env') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_labels_have_one_definition() -> None:
    import perception.labels as one
    import safflower_env.labels as alias

    assert alias.CLASS_NAMES is one.CLASS_NAMES and alias.stage_code is one.stage_code
    assert one.CLASS_NAMES[one.FILAMENT] == "filament" and one.NUM_CLASSES == 4
