"""agents.metrics: the episode statistics, metrics.csv and the update line."""

from agents.metrics import update_line


def line_end(line: str) -> str:
    return line.rsplit(", ", 1)[1]


def test_an_update_line_says_the_time_to_go_in_a_readable_unit():
    row = {"update": 3, "frames": 98304, "episodes": 3269, "mean_episode_reward": -9.2, "mean_final_f1": 0.75,
           "success_rate": 0.025, "mean_thruster_cost": 0.117, "candidate_return": -6.14}  # fmt: skip
    line = update_line(row, 45, 3, -6.14, 526.4, 12.2)
    assert line == (
        "update 3/45: 98,304 frames, 3,269 episodes, reward -9.200, final F1 0.750, success 0.025, thruster "
        "cost 0.117; best candidate -6.140 (the run's best -6.140, update 3); 526 s, about 12 s to go"
    )
    assert line_end(update_line(row, 45, 3, -6.14, 526.4, 600.0)) == "about 10 min to go"
    assert line_end(update_line(row, 45, 3, -6.14, 526.4, 42 * 526.4)) == "about 6.1 h to go"
    assert update_line({**row, "update": 45}, 45, 3, -6.14, 526.4, 0.0).endswith("; 526 s")
