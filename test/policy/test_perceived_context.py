"""The context a deployed policy builds from perception (fan_ros.policy.context.PerceivedContext) is the study's
context row from the same poses, and bad or missing perception is refused or reported, naming the topic."""

import numpy as np
import pytest

from fan_ros.core.errors import DimensionError
from fan_ros.policy.context import CONTEXT_DIM, PerceivedContext, context_row, episode_phases
from fan_ros.policy.features import ObservationSpec

BUTTON = ([0.42, -0.08, 0.76], [0.0, 0.0, 0.3826834, 0.9238795])
LEFT_TCP, RIGHT_TCP = [0.1, 0.25, 0.95], [0.3, -0.2, 0.9]


def filled(stale_after_s=0.2, horizon_s=5.5, arrival=10.0):
    context = PerceivedContext(["button"], horizon_s, stale_after_s)
    context.update("perception/button/pose", "world", *BUTTON, arrival)
    context.update("left/tcp_pose", "world", LEFT_TCP, [0, 0, 0, 1], arrival)
    context.update("right/tcp_pose", "world", RIGHT_TCP, [0, 0, 0, 1], arrival)
    return context


def test_the_row_is_the_study_row_of_the_same_poses_with_the_phase_in_seconds():
    context = filled()
    first = context.row(100.0)  # the episode starts at the first row
    later = context.row(102.75)
    expected = context_row([LEFT_TCP, RIGHT_TCP], {"button": (np.array(BUTTON[0]), np.array(BUTTON[1]))}, ["button"],
                           float(episode_phases(2.75, 5.5)))
    assert first.shape == (CONTEXT_DIM,) and first[-1] == 0.0
    np.testing.assert_array_equal(later, expected)
    assert later[-1] == 0.5
    assert context.row(200.0)[-1] == 1.0  # held at 1 past the horizon
    # 30 control steps into a 165-step episode is the same phase as 1 s into a 5.5 s one
    assert float(episode_phases(30, 165)) == pytest.approx(float(episode_phases(1.0, 5.5)))
    context.start_episode(300.0)
    assert context.row(300.0)[-1] == 0.0


def test_missing_and_stale_perception_name_the_topic():
    context = PerceivedContext(["button"], 5.5, 0.2)
    assert context.problem(0.0) == "no perception on perception/button/pose yet"
    context = filled(arrival=10.0)
    assert context.problem(10.1) == ""
    assert context.problem(10.5).startswith("perception on perception/button/pose stale (0.50 s)")
    context.update("perception/button/pose", "world", *BUTTON, 10.45)
    assert context.problem(10.5).startswith("perception on left/tcp_pose stale")
    with pytest.raises(DimensionError, match="no perception on"):
        PerceivedContext(["button"], 5.5, 0.2).row(0.0)


@pytest.mark.parametrize("frame, position, quaternion, message", [
    ("map", BUTTON[0], BUTTON[1], "frame 'map'"),
    ("world", [0.4, float("nan"), 0.7], BUTTON[1], "not finite"),
    ("world", BUTTON[0], [0, 0, 0, 2.0], "not a unit quaternion"),
    ("world", BUTTON[0][:2], BUTTON[1], "3 position and 4 quaternion"),
])
def test_bad_poses_are_refused_and_the_previous_one_kept(frame, position, quaternion, message):
    context = filled()
    before = context.row(0.0)
    with pytest.raises(DimensionError, match=message) as error:
        context.update("perception/button/pose", frame, position, quaternion, 11.0)
    assert "perception/button/pose" in str(error.value)
    np.testing.assert_array_equal(context.row(0.0), before)


def test_unknown_topics_and_bad_settings_are_refused():
    with pytest.raises(DimensionError, match="not one of the perceived topics"):
        filled().update("perception/cup/pose", "world", *BUTTON, 0.0)
    with pytest.raises(DimensionError, match="at most 4"):
        PerceivedContext(["a", "b", "c", "d", "e"], 5.0, 0.2)
    with pytest.raises(DimensionError, match="at least one object"):
        PerceivedContext([], 5.0, 0.2)
    with pytest.raises(DimensionError, match="horizon"):
        episode_phases(1.0, 0.0)


def test_the_observation_spec_carries_objects_and_horizon_through_json():
    spec = ObservationSpec(14, CONTEXT_DIM, "layout", ("press_button",), objects=("button",), horizon_s=5.5)
    back = ObservationSpec.from_json(spec.to_json(), 14)
    assert back == spec and back.objects == ("button",) and back.horizon_s == 5.5
    old = {k: v for k, v in spec.to_json().items() if k not in ("objects", "horizon_s")}  # a checkpoint from before
    assert ObservationSpec.from_json(old, 14).objects == ()
    with pytest.raises(DimensionError, match="no context features"):
        ObservationSpec(14, 0, objects=("button",))
