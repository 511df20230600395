"""The typed argparse values: ranges, finiteness and whole numbers checked at the parser,
and every numeric option of every command uses them, its range shown in ``--help``."""

from __future__ import annotations

import argparse

import pytest

from fpc.fpc_addon.cli import arguments as A
from fpc.fpc_addon.cli import main as cli


@pytest.mark.parametrize(
    ("kind", "good", "bad"),
    [
        (A.positive_int(10), {"1": 1, "10": 10, "1e1": 10, " 3 ": 3}, ["0", "11", "1.5", "x", "nan"]),
        (A.nonneg_int(5), {"0": 0, "5": 5}, ["-1", "6", "inf", ""]),
        (A.positive_float(2.0), {"2": 2.0, "1e-9": 1e-9}, ["0", "-0.1", "2.01", "nan", "inf"]),
        (A.nonneg_float(1.0), {"0": 0.0, "1": 1.0}, ["-1e-12", "NaN", "1.5"]),
        (A.finite_float(), {"-1e300": -1e300, "7": 7.0}, ["nan", "-inf", "1e400"]),
        (A.FRACTION, {"0.5": 0.5}, ["1.01", "-0.01"]),
        (A.SEED, {"0": 0, "4294967295": 4294967295}, ["-1", "4294967296"]),
    ],
)  # fmt: skip
def test_numbers_accept_their_range_only(kind, good, bad):
    for text, value in good.items():
        assert kind(text) == value and type(kind(text)) is type(value)
    for text in bad:
        with pytest.raises(argparse.ArgumentTypeError):
            kind(text)


def test_range_text_and_messages():
    assert A.positive_int(64).range_text == "an integer in [1, 64]"
    assert A.positive_float(100.0).range_text == "a number in (0, 100]"
    assert A.finite_float().range_text == "a finite number"
    assert A.Number(True, 0).range_text == "an integer >= 0"
    with pytest.raises(argparse.ArgumentTypeError, match=r"^0 is out of range: use an integer"):
        A.positive_int(3)("0")
    with pytest.raises(argparse.ArgumentTypeError, match=r"^'nan' is not a number in \[0, 1\]"):
        A.FRACTION("nan")
    assert A.device("CUDA:1") == "cuda:1" and A.device("auto") == "auto"
    with pytest.raises(argparse.ArgumentTypeError, match="use auto, cpu, cuda, cuda:N or mps"):
        A.device("gpu")


def _commands():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def test_every_numeric_option_is_typed_and_shows_its_range():
    """No command takes a bare int or float: each number goes through a checked type."""
    numeric = 0
    for name, command in _commands().items():
        for action in command._actions:
            assert action.type not in (int, float), f"fpc {name} {action.option_strings}"
            if isinstance(action.type, A.Number):
                numeric += 1
                assert f"[{action.type.range_text}]" in (
                    action.help or ""
                ), f"fpc {name} {action.option_strings}: no range in --help"
                if action.default is not None and action.nargs is None:
                    assert action.type.contains(action.default), (name, action.dest)
        assert any(a.dest == "debug" for a in command._actions), f"fpc {name}: no --debug"
    assert numeric >= 40


def test_every_command_that_writes_outputs_has_overwrite():
    writers = {
        "render-dataset", "preprocess", "train-motion", "keypoints", "train-expression",
        "solve", "sample-rig", "capture", "merge-dataset", "dataset-sheet", "demo", "live",
        "find-landmarks",
    }  # fmt: skip
    for name, command in _commands().items():
        has = any(a.dest == "overwrite" for a in command._actions)
        assert has == (name in writers), name


def test_usage_errors_are_one_line_with_status_2(capsys):
    assert (
        cli.main(["solve", "--take", "t", "--encoder", "e", "--out", "o.blend", "--fps", "0"]) == 2
    )
    assert capsys.readouterr().err == (
        "fpc: error: argument --fps: 0 is out of range: use a number in (0, 1000]; "
        "see `fpc solve --help`\n"
    )
    assert cli.main(["no-such-command"]) == 2
    assert capsys.readouterr().err.startswith("fpc: error: argument COMMAND: invalid choice")
    assert cli.main(["sample-rig", "--help"]) == 0
    assert "[an integer in [1, 64]]" in " ".join(capsys.readouterr().out.split())


def test_main_runs_as_a_script(tmp_path):
    """``blender --python fpc_addon/cli/main.py -- COMMAND`` runs the file as a script, not
    as a module of a package: nothing may import relatively before it loads the package."""
    import subprocess
    import sys
    from pathlib import Path

    main_py = Path(cli.__file__)
    done = subprocess.run(
        [sys.executable, str(main_py), "sample-rig", "--help"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("usage: fpc sample-rig")
