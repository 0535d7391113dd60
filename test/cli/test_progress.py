"""Progress people can follow: piped output gets a line at the start, at least every PIPED_EVERY_S and at the end
(phase, count, fields such as the loss, time left); a terminal gets a tqdm bar instead."""

import io

from conftest import ROOT, run_fan_ros

from fan_ros.cli.progress import PIPED_EVERY_S, Progress


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_piped_progress_prints_a_line_every_interval_with_loss_and_time_left():
    stream, clock = io.StringIO(), FakeClock()
    with Progress("training", 100, "steps", stream=stream, terminal=False, clock=clock) as progress:
        for step in range(100):
            clock.now = step * 0.5  # 0.5 s a step: 50 s in all
            progress.update(1, loss=1.0 / (step + 1))
    lines = stream.getvalue().splitlines()
    assert lines[0] == "training: 1/100 steps (1%), loss 1, 0 s elapsed, ~0 s left"
    assert lines[1] == "training: 21/100 steps (21%), loss 0.04762, 10 s elapsed, ~38 s left"
    # a line at 0, 10, 20, 30 and 40 s, and the closing one (at 49.5 s, the last update)
    assert [line.split(": ")[1].split(" ")[0] for line in lines] == ["1/100", "21/100", "41/100", "61/100", "81/100",
                                                                     "100/100"]
    assert lines[-1] == "training: 100/100 steps (100%), loss 0.01, 50 s elapsed"
    assert PIPED_EVERY_S == 10.0


def test_a_terminal_gets_a_bar_and_closing_twice_prints_nothing_more():
    stream = io.StringIO()
    progress = Progress("recording", 3, "episodes", stream=stream, terminal=True)
    progress.update(1, score=100.0)
    assert progress.bar.n == 1 and progress.bar.postfix == "score=100"
    progress.close()
    progress.close()
    progress.update(1)  # after close: ignored
    assert progress.done == 1
    assert "recording:" in stream.getvalue() and "/3 [" in stream.getvalue()  # tqdm's bar
    assert "elapsed" not in stream.getvalue()  # not the piped lines


def test_fan_ros_sim_demos_and_train_piped_report_their_progress(tmp_path):
    code, out, err = run_fan_ros("sim", "demos", "--task", "press_button", "-n", "2", "-o", tmp_path, timeout=180)
    assert code == 0, err
    assert "recording press_button demonstrations: 1/2 episodes (50%), score 100" in err
    assert "recording press_button demonstrations: 2/2 episodes (100%), score 100" in err
    assert "episode   0" not in out and "expert score mean 100.0" in out  # per-episode lines only with -v
    code, out, err = run_fan_ros("train", tmp_path / "press_button.mcap", "--stats",
                                 ROOT / "config" / "stats" / "sample_calibration.json", "-o", tmp_path / "policy",
                                 "--steps", "30", "--hidden", "16", "--layers", "1", timeout=180)
    assert code == 0, err
    assert "training press_button: 1/30 steps (3%), loss " in err
    assert "training press_button: 30/30 steps (100%), loss " in err
