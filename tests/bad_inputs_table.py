"""Print the bad inputs of ``tests/test_integrity.py`` and the one-line message of each (Markdown).

    python tests/bad_inputs_table.py > bad_inputs.md

Every row of the test tables (``YAML_CASES``: a file given to ``toolbox validate``; ``CLI_CASES``: a
command line) is run here as the tests run it, and the table shows the exit code and the message
actually printed (temporary paths shown as ``$TMP``); nothing is copied by hand. A run that would
start simulating fails the row instead (the simulation is replaced, as in the tests).
"""

from __future__ import annotations

import contextlib
import io
import shlex
import sys
import tempfile
from pathlib import Path
from unittest import mock

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import toolbox.experiments.runner as runner  # noqa: E402
from tests.test_integrity import CLI_CASES, YAML_CASES, cli_argv, write_case_file  # noqa: E402
from toolbox.cli import main  # noqa: E402


def _never(*args, **kwargs):
    raise AssertionError("simulated although the input is invalid")


def _call(argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with (
        mock.patch.object(runner, "run_scenario", _never),
        contextlib.redirect_stderr(err),
        contextlib.redirect_stdout(io.StringIO()),
    ):
        rc = main(argv)
    return rc, err.getvalue().strip()


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ⏎ ")


def rows() -> list[tuple[str, str, int, str, bool]]:
    """(case, input, exit code, message, the expected field text found) for every row of both tables."""
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for case, kind, content, needle in YAML_CASES:
            path = write_case_file(folder, case, content)
            rc, msg = _call(["validate", str(path)])
            shown = f"`toolbox validate` a {kind} file"
            msg = msg.replace(tmp, "$TMP").replace(str(ROOT) + "/", "")
            out.append((case, shown, rc, msg, needle in msg))
        for case, argv, needle in CLI_CASES:
            sub = folder / case
            sub.mkdir()
            full = cli_argv(sub, argv)
            rc, msg = _call(full)
            shown_argv = [a if len(a) <= 120 else f"{a[:12]}…({len(a)} characters)" for a in argv]
            line = "toolbox " + shlex.join(shown_argv).replace(str(ROOT) + "/", "")
            msg = msg.replace(str(sub), "$TMP").replace(str(ROOT) + "/", "")
            out.append((case, f"`{_cell(line)}`", rc, msg, needle in msg))
    return out


def main_table() -> int:
    table = rows()
    print("| # | bad input | given as | exit | one-line message |")
    print("| --- | --- | --- | --- | --- |")
    for i, (case, shown, rc, msg, found) in enumerate(table, 1):
        flag = "" if found and rc == 2 else " **(not as the test expects)**"
        print(f"| {i} | {case} | {shown} | {rc} | {_cell(msg)}{flag} |")
    bad = sum(1 for *_, rc, _, found in table if not (found and rc == 2))
    print(f"\n{len(table)} bad inputs, {len(table) - bad} refused with exit 2 and the expected field named.")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main_table())
