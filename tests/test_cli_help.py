"""The command line explains itself to a newcomer: help answers without loading the heavy
libraries, every option says what it does and its default, --version, presets are
checkpoints only, and `fit` picks a start when none is named."""

from __future__ import annotations

import argparse
import importlib
import json
import subprocess
import sys

import pytest
from conftest import REPO, shared_path

import lanetorch
from lanetorch.cli import COMMANDS, HelpFormatter, build_parser, command_module, main
from lanetorch.presets import preset_names

HEAVY = ("torch", "numpy", "cv2", "kornia", "rosbags", "rospy")


@pytest.mark.parametrize("command", [None, *COMMANDS])
def test_help_loads_no_heavy_library(command):
    """`lanetorch --help` and `lanetorch CMD --help` import none of torch, numpy, OpenCV,
    Kornia, rosbags: that is what makes them answer at once (~0.04 s, measured with
    benchmarks/bench_cli_help.py)."""
    argv = ["--help"] if command is None else [command, "--help"]
    code = ("import sys\nfrom lanetorch.cli import main\n"
            f"try:\n    main({argv!r})\nexcept SystemExit:\n    pass\n"
            f"print('LOADED', [m for m in {HEAVY!r} if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=REPO, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "usage: lanetorch" in out.stdout
    assert out.stdout.strip().splitlines()[-1] == "LOADED []"


def _sub_parser(name: str) -> argparse.ArgumentParser:
    parser = build_parser(name)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]


@pytest.mark.parametrize("command", list(COMMANDS))
def test_every_option_has_help_and_shows_its_default(command):
    p = _sub_parser(command)
    text = p.format_help()
    for action in p._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        assert action.help and len(action.help) > 8, (command, action.dest)
        shown = HelpFormatter("x")._get_help_string(action)
        if action.option_strings and action.default not in (None, False, "") \
                and action.nargs != 0:
            assert "default" in shown.lower(), (command, action.dest, shown)
    assert COMMANDS[command] == importlib.import_module(command_module(command)).HELP
    assert "More: " in text


def test_top_level_help_is_for_users(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "``" not in out and "lane detection" in out
    for name in COMMANDS:
        assert name in out


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"lanetorch {lanetorch.__version__}"
    from importlib.metadata import version
    assert version("lanetorch") == lanetorch.__version__


def test_no_arguments_prints_the_commands(capsys):
    assert main([]) == 2
    err = capsys.readouterr().err
    assert "detect" in err and "fit" in err


def test_unknown_command_is_named(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["detcet"])
    assert exc.value.code == 2
    assert "invalid choice: 'detcet'" in capsys.readouterr().err


def test_presets_are_checkpoints_only(capsys):
    names = preset_names()
    assert {"highway", "gem", "culane", "snow", "snow-fitted", "highway-handset"} <= set(names)
    assert not [n for n in names if n.endswith(".report")]
    with pytest.raises(SystemExit):
        main(["detect", "--help"])
    out = capsys.readouterr().out
    assert "report" not in out and "snow-fitted" in out
    # a report beside the checkpoints is not a preset
    assert main(["detect", str(REPO / "README.md"), "--preset", "culane.report", "--out",
                 "unused"]) == 2
    assert "unknown preset 'culane.report'" in capsys.readouterr().err


def test_a_preset_name_given_as_a_checkpoint_file_points_to_preset(tmp_path, capsys,
                                                                   monkeypatch):
    monkeypatch.chdir(tmp_path)   # no file called "highway" here
    assert main(["detect", str(REPO / "README.md"), "--checkpoint", "highway", "--out",
                 "unused"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "highway: cannot read checkpoint" in err
    assert "`--preset highway`" in err
    # a missing file that is not a preset's name gets no such hint
    assert main(["detect", str(REPO / "README.md"), "--checkpoint", "mine.json", "--out",
                 "unused"]) == 2
    assert "--preset" not in capsys.readouterr().err


def test_constants_kept_light_agree_with_their_sources():
    from lanetorch.cli import detect, eval, filters
    from lanetorch.conditioning.noise_study import DEFAULT_LEVELS
    from lanetorch.io.labels import FORMATS
    from lanetorch.io.rosbag import DEFAULT_TOPIC

    assert detect.DEFAULT_TOPIC == DEFAULT_TOPIC
    assert eval.FORMATS == FORMATS
    assert tuple(filters.NOISE_KINDS) == tuple(DEFAULT_LEVELS)


def test_fit_without_init_starts_from_the_scenario(tmp_path, capsys):
    out = tmp_path / "g.json"
    assert main(["fit", "--render", "gem", "--frames", "3", "--steps", "5",
                 "--out", str(out)]) == 0
    assert "starting from gem-handset" in capsys.readouterr().out
    report = json.loads(out.with_suffix(".report.json").read_text())
    assert report["init"] == "gem-handset"


def test_fit_without_init_starts_from_the_frame_size(tmp_path, capsys):
    data = shared_path("culane", "06030819_0755")
    out = tmp_path / "c.json"
    assert main(["fit", "--data", str(data), "--format", "culane", "--frames", "3",
                 "--steps", "5", "--geometry-only", "--out", str(out)]) == 0
    assert "starting from culane-handset (the hand-set start made for 1640x590" in \
        capsys.readouterr().out


def test_fit_without_init_on_a_folder_without_scenario(tmp_path, capsys):
    assert main(["fit", "--data", str(tmp_path), "--out", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err
    assert "dataset.json" in err and "--init" in err
