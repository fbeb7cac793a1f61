"""The paper's figures are produced as non-empty images of the documented size."""

import matplotlib.image

from eval.plots import main


def test_figures_of_a_run(run_dir, capsys):
    assert main(["--run", str(run_dir), "--realisations", "3"]) == 0
    for name in ("responses", "barycenters", "reward", "actuators"):
        image = matplotlib.image.imread(run_dir / f"{name}.png")
        assert image.shape[:2] == (700, 1000), name
        assert image[..., :3].std() > 0.01, name  # not blank
    assert "responses.png" in capsys.readouterr().out


def test_missing_run_files(tmp_path, capsys):
    assert main(["--run", str(tmp_path)]) == 2
    assert "lacks ['config.json'" in capsys.readouterr().err
