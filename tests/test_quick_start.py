"""The command line's start: help without the heavy imports, checks before anything is built,
damaged files refused in one line, and what a run derives from its map kept for the next run."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from scaleframe.cli import build_parser, main

COMMANDS = sorted(build_parser()._subparsers._group_actions[0].choices)  # type: ignore[union-attr]


def _imported_after(argv: list[str]) -> set[str]:
    """The heavy modules imported by parsing ``argv`` (which ends in --help) in a fresh interpreter."""
    code = ("import json, sys\nfrom scaleframe.cli import main\n"
            f"code = main({json.dumps(argv)})\n"
            "print(json.dumps([code, [m for m in ('torch', 'cv2', 'mujoco') if m in sys.modules]]))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    exit_code, modules = json.loads(proc.stdout.strip().splitlines()[-1])
    assert exit_code == 0, proc.stdout
    return set(modules)


@pytest.mark.parametrize("argv", [["--help"], ["run", "--help"], ["map", "info", "--help"], ["eval", "--help"]])
def test_help_imports_neither_torch_nor_opencv_nor_mujoco(argv):
    assert _imported_after(argv) == set()


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_answers_help_with_its_usage(command, capsys):
    assert main([command, "--help"]) == 0
    assert capsys.readouterr().out.startswith(f"usage: scaleframe {command}")


def test_map_info_help_names_the_hop_the_map_module_counts():
    from scaleframe.navigation.topological_map import FAR_M

    info = build_parser()._subparsers._group_actions[0].choices["map"]  # type: ignore[union-attr]
    text = info._subparsers._group_actions[0].choices["info"].format_help()  # type: ignore[union-attr]
    assert f"over {FAR_M:g} m" in " ".join(text.split())
