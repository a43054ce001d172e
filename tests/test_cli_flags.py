"""One option vocabulary across commands: ``--rate-hz`` and ``--rate-wpm``.

The retired ``--rate`` is gone: it is rejected (exit 2), and no option is accepted
abbreviated, so it cannot live on as a prefix of ``--rate-wpm``.
"""
from __future__ import annotations

import argparse
import json

import pytest

from wavesync_motion.cli import build_parser, main

SCRIPT, TIMINGS, OUT = "script.json", "--timings=t.json", "--out=o"
BASE = {"say": ["say", "Hi."], "speak": ["speak", "Hi.", OUT], "schedule": ["schedule", SCRIPT, TIMINGS, OUT]}
NEW = {"say": ("--rate-wpm", "rate_wpm", 140), "speak": ("--rate-wpm", "rate_wpm", 140),
       "schedule": ("--rate-hz", "rate_hz", 50.0)}


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


@pytest.mark.parametrize("command", sorted(NEW))
def test_new_flag_parses_and_the_removed_one_is_rejected(command, capsys):
    flag, dest, value = NEW[command]
    args = build_parser().parse_args([*BASE[command], flag, str(value)])
    assert getattr(args, dest) == value
    assert capsys.readouterr().err == ""
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args([*BASE[command], "--rate", str(value)])
    assert exc.value.code == 2
    assert "--rate" in capsys.readouterr().err


@pytest.mark.parametrize("command", sorted(NEW))
def test_no_option_is_accepted_abbreviated(command, capsys):
    flag, _, value = NEW[command]
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args([*BASE[command], flag[:-1], str(value)])
    assert exc.value.code == 2
    assert "unrecognized arguments" in capsys.readouterr().err


@pytest.mark.parametrize("command", sorted(NEW))
def test_rate_defaults(command):
    from wavesync_motion.planning.composition.params import DEFAULT_RATE_HZ

    _, dest, _ = NEW[command]
    args = build_parser().parse_args(BASE[command])
    assert getattr(args, dest) == (DEFAULT_RATE_HZ if dest == "rate_hz" else None)


def test_no_command_shows_a_bare_rate_option():
    """``--rate`` is hidden everywhere; a rate option names its unit."""
    for name, sub in _subparsers(build_parser()).items():
        help_text = sub.format_help()
        assert "--rate " not in help_text and "--rate\n" not in help_text, name
        for action in sub._actions:
            rates = [o for o in action.option_strings if o.startswith("--rate")]
            if rates and action.help is not argparse.SUPPRESS:
                assert rates[0] in ("--rate-hz", "--rate-wpm"), (name, rates)


def test_speak_rate_wpm_reaches_the_synthesizer(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["speak", "Hello everyone, welcome.", "--out", str(out), "--rate-wpm", "140"]) == 0
    assert json.loads((out / "timings.json").read_text())["rate_wpm"] == 140
    with pytest.raises(SystemExit) as exc:
        main(["speak", "Hello everyone, welcome.", "--out", str(out), "--rate", "200"])
    assert exc.value.code == 2
    assert json.loads((out / "timings.json").read_text())["rate_wpm"] == 140   # nothing was overwritten
