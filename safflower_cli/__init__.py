"""The `safflower` commands: one module per subcommand, above every library it dispatches to.

Layering (`tests/test_structure.py`): `safflower_cli` -> `agents` -> `safflower_env` -> `perception`. Each
subcommand module defines `add_arguments(parser)` and `run(args) -> int` and turns its flags into the typed
arguments of library functions; argparse lives only here. `python -m safflower_cli` is the console script.
"""

from __future__ import annotations

from safflower_cli.main import COMMANDS, add_common_arguments, build_parser, command_module, error_line, main

__all__ = ["COMMANDS", "add_common_arguments", "build_parser", "command_module", "error_line", "main"]
