"""The README's Python example runs as written (with the shipped weights: perception targets)."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_example_runs():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.DOTALL)
    assert blocks, "README.md has no python example"
    namespace: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)  # noqa: S102 - our own documentation
    info = namespace["info"]
    assert {"is_success", "harvest_success", "distance", "contacts"} <= set(info)
    namespace["env"].close()


def test_readme_tables_are_generated_not_typed():
    text = README.read_text()
    blocks = re.findall(r"<!-- BEGIN generated:(\w+) -->", text)
    ends = re.findall(r"<!-- END generated:(\w+) -->", text)
    assert blocks and blocks == ends
    from importlib.util import module_from_spec, spec_from_file_location

    spec = spec_from_file_location("readme_tables", README.parent / "bench" / "readme_tables.py")
    mod = module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert set(blocks) <= set(mod.SECTIONS)
    assert mod.render(text) == text, "README tables are stale: run `python bench/readme_tables.py`"
