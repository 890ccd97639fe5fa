# SPDX-License-Identifier: GPL-3.0-or-later
"""The one home of the solve options (core.solver.options): specs, checks at the range ends, plain-value round trips,
the command line generated from them, errors worded per front end, and every command line the README shows."""

from __future__ import annotations

import dataclasses
import re
import shlex

import numpy as np
import pytest

from support import ROOT
from core.cli import build_parser, main
from core.cli.common import flag, message
from core.errors import InputError, option_ref
from core.solver.kinematics import JointLimits
from core.solver.options import KINDS, SolveOptions, default

PRODUCT_DEFAULTS = {"fps": None, "error_bound": 0.005, "filter_strength": 0.5, "ik_every_frame": False,
                    "reach_tolerance": 0.15, "max_reprojection_px": 15.0, "align": "auto", "up": None,
                    "scale_mode": "head_height"}
"""The defaults the README and docs/pipeline.md promise (written out here, not read from the code)."""


def test_every_field_has_a_spec_and_the_promised_default():
    specs = SolveOptions.specs()
    assert list(specs) == [f.name for f in dataclasses.fields(SolveOptions)]
    opt = SolveOptions()
    for name, spec in specs.items():
        assert spec.name == name and spec.kind in KINDS and spec.label and spec.help
        if name == "limits":
            np.testing.assert_array_equal(spec.default.table, JointLimits.paper().table)
            np.testing.assert_array_equal(opt.limits.table, JointLimits.paper().table)
            continue
        assert spec.default == PRODUCT_DEFAULTS[name] == getattr(opt, name) == default(name), name
        if spec.kind == "choice":
            assert spec.default in spec.choice_ids and all(len(c) == 3 for c in spec.choices)


@pytest.mark.parametrize("name", [n for n, s in SolveOptions.specs().items() if s.kind == "float"])
def test_float_ranges_accept_their_ends_and_refuse_beyond(name):
    spec = SolveOptions.specs()[name]
    SolveOptions(**{name: spec.max}).check()
    with pytest.raises(InputError, match=rf"option {name} must be in .*got") as e:
        SolveOptions(**{name: spec.max * 1.0001}).check()
    assert e.value.option == name
    if spec.min_open:
        with pytest.raises(InputError, match=name):
            SolveOptions(**{name: spec.min}).check()
        SolveOptions(**{name: spec.min + 1e-9}).check()
    else:
        SolveOptions(**{name: spec.min}).check()
        with pytest.raises(InputError, match=name):
            SolveOptions(**{name: spec.min - 1e-6}).check()
    for bad in (float("nan"), float("inf"), True, "0.1"):
        with pytest.raises(InputError, match=f"option {name} must be a finite number"):
            SolveOptions(**{name: bad}).check()


def test_choices_bools_vectors_and_limits_are_checked():
    with pytest.raises(InputError, match=r"option align must be one of auto, keep, estimate, got 'sideways'"):
        SolveOptions(align="sideways").check()
    with pytest.raises(InputError, match="option ik_every_frame must be true or false"):
        SolveOptions(ik_every_frame=1).check()
    with pytest.raises(InputError, match="option up must be three finite numbers, not all zero"):
        SolveOptions(up=(0.0, 0.0, 0.0)).check()
    with pytest.raises(InputError, match="option up must be three"):
        SolveOptions(up=(0.0, 1.0)).check()
    with pytest.raises(InputError, match="option limits must be a core.solver.kinematics.JointLimits"):
        SolveOptions(limits={"LeftArm": 1}).check()
    with pytest.raises(InputError, match="option error_bound must be set"):
        SolveOptions(error_bound=None).check()
    SolveOptions(up=(0, 0, 1), fps=None).check()


def test_from_mapping_takes_plain_values_and_round_trips():
    lim = JointLimits.paper().to_dict()
    lim["LeftArm"][1] = [-80.0, 60.0]
    values = {"fps": 50, "error_bound": 0.01, "limits": lim, "up": [0, 0, 1], "align": "keep", "scale_mode": "none",
              "ik_every_frame": True, "filter_strength": None}
    opt = SolveOptions.from_mapping(values)
    assert opt.fps == 50 and opt.up == (0.0, 0.0, 1.0) and opt.filter_strength == 0.5   # None = the default
    assert opt.limits.table[0, 1].tolist() == [-80.0, 60.0]
    back = SolveOptions.from_mapping(opt.to_mapping())
    for name in SolveOptions.specs():
        a, b = getattr(opt, name), getattr(back, name)
        assert (np.array_equal(a.table, b.table) if name == "limits" else a == b), name
    with pytest.raises(InputError, match="unknown solve option 'error_bounds'") as e:
        SolveOptions.from_mapping({"error_bounds": 0.01})
    assert e.value.option == "error_bounds"
    with pytest.raises(InputError, match="option limits must be"):
        SolveOptions.from_mapping({"limits": {"LeftArm": [[0, 1]]}})
    with pytest.raises(InputError, match="option reach_tolerance must be in 0..2"):
        SolveOptions.from_mapping({"reach_tolerance": 3})


def test_errors_are_worded_by_each_front_end():
    e = InputError(f"set {option_ref('max_reprojection_px')} or {option_ref('up')}", path="take.csv", where="line 2")
    assert str(e) == "take.csv, line 2: set option max_reprojection_px or option up"
    assert message(e) == "take.csv, line 2: set --max-reprojection-px or --up"
    assert e.text(lambda n: n.upper()) == "take.csv, line 2: set MAX_REPROJECTION_PX or UP"
    assert e.options == ("max_reprojection_px", "up") and e.option == "max_reprojection_px"
    assert InputError("a {brace} stays", option="fps").text(flag) == "a {brace} stays"


def test_the_command_line_has_one_flag_per_option_with_unit_default_and_range():
    solve = build_parser()._subparsers._group_actions[0].choices["solve"]
    actions = {a.dest: a for a in solve._actions}
    for name, spec in SolveOptions.specs().items():
        a = actions[name]
        assert a.option_strings == ["--" + name.replace("_", "-")] and a.default is None
        if spec.kind == "float":
            assert spec.range_text() in a.help
            if spec.default is not None:
                assert f"default {spec.default:g}" in a.help
        if spec.kind == "choice":
            assert tuple(a.choices) == spec.choice_ids
    args = solve.parse_args(["--tracks3d", "t.trc", "--out", "m.json", "--error-bound", "0.01", "--up", "0", "0",
                             "1", "--max-reprojection-px", "8", "--ik-every-frame", "--no-scale"])
    from core.cli.solve import solve_options

    opt = solve_options(args)
    assert (opt.error_bound, opt.up, opt.max_reprojection_px, opt.ik_every_frame, opt.scale_mode) == \
        (0.01, (0.0, 0.0, 1.0), 8.0, True, "none")
    assert solve_options(solve.parse_args(["--tracks3d", "t.trc", "--out", "m.json"])).to_mapping() == \
        SolveOptions().to_mapping()


def test_the_options_given_go_back_to_an_argument_list_that_parses_to_the_same(tmp_path):
    """option_argv (how the batch hands its options to a take's process) is the inverse of the parser: every kind,
    exact floats, the limits file made absolute; options not given stay out; --no-scale and --scale-mode agree."""
    import argparse
    import json

    from core.cli.options import add_option_arguments, option_argv, option_values

    p = argparse.ArgumentParser()
    add_option_arguments(p)
    lim = tmp_path / "lim.json"
    lim.write_text(json.dumps(JointLimits.paper().to_dict()))
    given = ["--fps", "29.97", "--error-bound", "0.1234567891", "--ik-every-frame", "--align", "keep", "--up",
             "0", "1e-3", "1", "--limits", str(lim), "--no-scale"]
    args = p.parse_args(given)
    argv = option_argv(args)
    assert argv[argv.index("--limits") + 1] == str(lim.resolve())
    back = p.parse_args(argv)
    assert option_values(back) == option_values(args)
    assert option_values(args)["error_bound"] == 0.1234567891 and option_values(args)["scale_mode"] == "none"
    assert option_argv(p.parse_args([])) == [] and option_values(p.parse_args([])) == {}
    with pytest.raises(InputError, match="--no-scale contradicts option scale_mode head_height") as e:
        option_values(p.parse_args(["--no-scale", "--scale-mode", "head_height"]))
    assert message(e.value) == "--no-scale contradicts --scale-mode head_height"


def test_a_bad_option_on_the_command_line_names_its_flag(tmp_path, capsys):
    rc = main(["solve", "--tracks3d", "x.trc", "--out", str(tmp_path / "m.json"), "--error-bound", "0"])
    err = capsys.readouterr().err
    assert rc == 2 and err.strip() == "error: --error-bound must be in 0.0005..0.5 m, got 0.0"


def _readme_commands():
    text = (ROOT / "README.md").read_text()
    out = []
    for block in re.findall(r"```sh\n(.*?)```", text, re.S):
        for cmd in block.replace("\\\n", " ").splitlines():
            cmd = cmd.split("  #")[0].strip()
            if " -m core " in cmd:
                out.append(shlex.split(cmd.split(" -m core ", 1)[1]))
    return out


def test_every_command_line_the_readme_shows_parses():
    cmds = _readme_commands()
    assert len(cmds) >= 8 and {c[0] for c in cmds} >= {"solve", "body", "sample", "calibrate", "markers", "track"}
    parser = build_parser()
    for argv in cmds:
        args = parser.parse_args(argv)           # argparse exits (SystemExit) on anything it does not accept
        assert args.func is not None, argv
