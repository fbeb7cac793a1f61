"""agents.train: the command's flags, help and notes."""

from pathlib import Path

import pytest

from agents.train import build_parser, main, resolve_config


def test_a_scenario_can_unbound_the_log_std(tmp_path):
    speed = (Path(__file__).parents[1] / "configs" / "scenarios" / "speed.toml").read_text()
    (tmp_path / "wide.toml").write_text(
        speed.replace("total_frames = 20000", 'total_frames = 20000\nlog_std_max = "none"')
    )
    assert (
        resolve_config(build_parser().parse_args(["--scenario", str(tmp_path / "wide.toml")])).ppo.log_std_max
        is None
    )
    assert resolve_config(build_parser().parse_args([])).ppo.log_std_max == 1.5
    with pytest.raises(ValueError, match="ppo.n_epochs must be int, got 'none'"):
        (tmp_path / "bad.toml").write_text(
            speed.replace("total_frames = 20000", 'total_frames = 20000\nn_epochs = "none"')
        )
        resolve_config(build_parser().parse_args(["--scenario", str(tmp_path / "bad.toml")]))


def test_a_total_that_is_not_whole_rollouts_is_said():
    from agents.train import rollout_note

    config = resolve_config(build_parser().parse_args(["--num-envs", "16"]))  # speed: 20,000 frames
    assert rollout_note(config, "the scenario's ppo.total_frames") == (
        "note: the scenario's ppo.total_frames 20,000 is less than one rollout (2048 steps x 16 "
        "environments = 32,768 frames): the run trains 1 update, 32,768 frames"
    )
    whole = resolve_config(build_parser().parse_args(["--num-envs", "16", "--total-frames", "65536"]))
    assert rollout_note(whole, "--total-frames") is None


def test_cli_help_and_bad_flags(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    for flag in ("--n-steps", "--ent-coef", "--resume", "--num-collectors", "--checkpoint-every"):
        assert flag in text
    assert main(["--num-envs", "0", "--no-progress"]) == 2
    assert "--num-envs must be in 1..1,000,000, got 0" in capsys.readouterr().err
    assert main(["--scenario", "sprint"]) == 2
    assert "unknown scenario 'sprint'" in capsys.readouterr().err
