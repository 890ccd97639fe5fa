# SPDX-License-Identifier: GPL-3.0-or-later
"""Stages 4 and 5: head-height scaling and the body-length (reach) constraints."""

import numpy as np
import pytest

from core.body import default_body
from core.solver.constraints import actor_head_height, reach_constraints, scale_factor
from core.errors import CaptureError
from core.solver.kinematics import forward_kinematics


def standing_take(body, n=200, rng=None):
    """Effectors of a body standing at rest (arms down, legs straight) with a little sway."""
    ch = np.zeros((n, 15))
    ch[:, 2] = body.head_height
    ch[:, 3:] = [-90, 0, 0, 270, 0, 0, -90, 0, 0, 270, 0, 0]
    if rng is not None:
        ch[:, 0:2] += rng.normal(0, 0.01, (n, 2))
    return forward_kinematics(ch, body)["effectors"]


def test_head_height_of_a_standing_actor(rng):
    actor = default_body(1.62)
    P = standing_take(actor, rng=rng)
    h, info = actor_head_height(P)
    assert h == pytest.approx(actor.head_height, abs=1e-9)
    assert info["standing_frames"] == len(P)


def test_head_height_ignores_crouches_and_jumps(rng):
    actor = default_body(1.80)
    P = standing_take(actor, n=300, rng=rng)
    P[100:140, :, 2] += 0.4     # a jump: everything goes up, feet leave the floor
    P[200:260, 0, 2] -= 0.5     # a crouch: the head goes down, the feet stay
    h, _ = actor_head_height(P)
    assert abs(h - actor.head_height) < 0.02


def test_scale_factor_is_ratio_of_head_heights():
    char = default_body(1.75)
    assert scale_factor(1.2 * char.head_height, char) == pytest.approx(1.2)
    with pytest.raises(CaptureError, match="head height"):
        scale_factor(0.05, char)
    with pytest.raises(CaptureError, match="never seen"):
        actor_head_height(np.full((10, 5, 3), np.nan))


def test_reach_drops_only_clearly_out_of_reach():
    body = default_body(1.75)
    P = standing_take(body, n=4)
    arm = body.lengths["LeftUpperArm"] + body.lengths["LeftForearm"]
    sh = P[:, 0] + body.offsets["LeftShoulder"]
    # frame 0: exactly at full reach straight down; 1: 10 % past; 2: 30 % past; 3: missing head
    for i, f in enumerate((1.0, 1.10, 1.30)):
        P[i, 1] = sh[i] + np.array([0, 0, -arm * f])
    P[3, 0] = np.nan
    dropped, ratio = reach_constraints(P, body, tolerance=0.15)
    assert ratio[0, 0] == pytest.approx(1.0) and ratio[1, 0] == pytest.approx(1.10)
    assert dropped[:, 1].tolist() == [False, False, True, False]
    assert not dropped[:, 0].any(), "the head is never dropped by reach"
    assert np.isnan(ratio[3]).all()
    # with no tolerance the 10 % frame goes too
    assert reach_constraints(P, body, tolerance=0.0)[0][1, 1]


def test_reach_keeps_long_out_of_reach_stretches_drops_blips():
    """A hand out of reach for a moment is an error (dropped); out of reach for a long stretch is the character's
    proportions (kept: the IK clamps it)."""
    body = default_body(1.75)
    P = standing_take(body, n=120)
    arm = body.lengths["LeftUpperArm"] + body.lengths["LeftForearm"]
    sh = P[:, 0] + body.offsets["LeftShoulder"]
    P[10:13, 1] = sh[10:13] + [0, 0, -arm * 1.5]     # 3 frames = 0.05 s at 60 fps
    P[40:100, 1] = sh[40:100] + [0, 0, -arm * 1.3]   # 1 s
    dropped, _ = reach_constraints(P, body, tolerance=0.15, fps=60.0)
    assert dropped[10:13, 1].all()
    assert not dropped[40:100, 1].any()
    assert dropped[:, 1].sum() == 3
    # without a frame rate every out-of-reach sample goes (the paper's rule)
    assert reach_constraints(P, body, tolerance=0.15)[0][:, 1].sum() == 63
