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


def test_readme_rl_example_runs_torch_on_one_thread_and_an_env_belongs_to_one_thread():
    """The first RL example sets `torch.set_num_threads(1)` before it builds the model (issue 30: several
    times slower on torch's default threads here), and the README says an env belongs to one thread."""
    import ast

    text = README.read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.DOTALL)
    rl = next(b for b in blocks if "stable_baselines3" in b)
    calls = [n for n in ast.walk(ast.parse(rl)) if isinstance(n, ast.Call)]

    def line_of(match) -> int:
        return min((n.lineno for n in calls if match(n)), default=10**9)

    threads = line_of(
        lambda n: ast.unparse(n.func) == "torch.set_num_threads" and [ast.unparse(a) for a in n.args] == ["1"]
    )
    model = line_of(lambda n: ast.unparse(n.func) in ("SAC", "PPO", "TD3", "DDPG", "A2C"))
    assert threads < model < 10**9, "the first RL example must set torch.set_num_threads(1) before the model"
    assert "an env belongs to one thread" in " ".join(text.lower().split())
