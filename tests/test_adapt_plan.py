"""The batch plan of `restore_many` (`adaptation.plan.plan_batches`), on hand-worked lengths."""

import dataclasses

import pytest

from mjxrestore.adaptation.plan import Batch, plan_batches


def test_plan_groups_lengths_pads_to_the_bucket_and_caps_the_slots():
    # bucket 64: 30, 31 and 64 frames are in the class of 64 (64 >= each), 200 in that of 256
    # (64, 128 < 200). Group [0, 1, 3] is padded to its longest, 64 -> 64 frames; group [2] to
    # the multiple of 64 that holds 200: 256. Slots: min(2, 3) = 2 and min(2, 1) = 1.
    assert plan_batches([30, 31, 200, 64], 64, 2) == [Batch((0, 1, 3), 64, 2),
                                                      Batch((2,), 256, 1)]
    # slots None: every clip of a group at once
    assert plan_batches([30, 31, 200, 64], 64, None) == [Batch((0, 1, 3), 64, 3),
                                                         Batch((2,), 256, 1)]
    # one program for all, padded to the longest clip's bucket
    assert plan_batches([30, 31, 200, 64], 64, 2, group_lengths=False) == [
        Batch((0, 1, 2, 3), 256, 2)]
    assert plan_batches([30, 31, 200, 64], 64, None, group_lengths=False) == [
        Batch((0, 1, 2, 3), 256, 4)]
    # the padded length is the bucket multiple of the longest clip, not its class's bound:
    # 130 frames are in the class of 256 and padded to 192; 65 in that of 128, padded to 128
    assert plan_batches([130, 65], 64, 8) == [Batch((1,), 128, 1), Batch((0,), 192, 1)]


def test_plan_of_no_clips_and_bad_arguments():
    assert plan_batches([], 64, 2) == [] and plan_batches([], 64, None, False) == []
    with pytest.raises(ValueError, match="bucket"):
        plan_batches([30], 0, 2, group_lengths=False)
    for bad in (0, -1, True, 2.0):
        with pytest.raises(ValueError, match="slots"):
            plan_batches([30], 64, bad)
    with pytest.raises(dataclasses.FrozenInstanceError):  # a plan is built once
        Batch((0,), 64, 1).slots = 2

