"""Untrusted obstacle patches enclosed by ground take the ground's label."""

from __future__ import annotations

import numpy as np

from vpcli.config import PipelineParams
from vpcli.core.confidence import label_enclosed

SHARE = PipelineParams().confidence.enclosed_share


def test_an_untrusted_patch_inside_the_ground_becomes_ground() -> None:
    plane = np.full((60, 80), 255, np.uint8)
    untrusted = np.zeros((60, 80), bool)
    plane[20:30, 20:40] = 0  # a lane mark whose flow failed and whose gray values moved
    untrusted[20:30, 20:40] = True
    out = label_enclosed(plane, untrusted, SHARE)
    assert (out == 255).all()
    # a patch at the image's edge: only its border inside the image counts
    plane[50:, 60:] = 0
    untrusted[50:, 60:] = True
    assert (label_enclosed(plane, untrusted, SHARE) == 255).all()


def test_a_patch_whose_border_is_obstacle_stays_obstacle() -> None:
    plane = np.full((60, 80), 255, np.uint8)
    untrusted = np.zeros((60, 80), bool)
    # a textureless box: its untrusted face inside trusted edges that disagree with the ground
    plane[18:32, 18:42] = 0
    untrusted[20:30, 20:40] = True
    out = label_enclosed(plane, untrusted, SHARE)
    assert (out[18:32, 18:42] == 0).all()
    # an untrusted patch reaching up into the obstacles above the ground
    plane[:10] = 0
    untrusted[:] = False
    untrusted[5:25, 50:60] = True
    plane[5:25, 50:60] = 0
    out = label_enclosed(plane, untrusted, SHARE)
    assert (out[5:25, 50:60] == 0).all()
    # trusted obstacle pixels are never relabelled
    assert (out[:5] == 0).all()


def test_the_share_decides() -> None:
    plane = np.full((40, 40), 255, np.uint8)
    untrusted = np.zeros((40, 40), bool)
    plane[10:20, 10:20] = 0
    untrusted[10:20, 10:20] = True
    plane[10:20, 20] = 0  # a quarter of its border (trusted) is obstacle
    assert (label_enclosed(plane, untrusted, 0.9)[10:20, 10:20] == 0).all()
    assert (label_enclosed(plane, untrusted, 0.7)[10:20, 10:20] == 255).all()
