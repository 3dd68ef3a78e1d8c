"""``busuq design run --dist FILE`` on a fleet file with a point mass at the empty bus:
the reported statistics against an independent linear model over the same distribution."""

from __future__ import annotations

import json

import numpy as np
import pytest

from busuq.cli import main
from busuq.design.spectral import RoadSpectrum
from busuq.envs.params import load_preset
from busuq.uq import BoundedKDE, Mixture, PointMass, save_distribution


@pytest.mark.slow
@pytest.mark.parametrize("atom_probability", [0.06, 0.25])
def test_design_run_on_a_fleet_file_with_an_atom_matches_an_independent_model(
        capsys, tmp_path, independent_model, atom_probability) -> None:
    rng = np.random.default_rng(17)
    points = np.clip(rng.normal(16_300.0, 1_600.0, 200), 12_200.0, 20_000.0)
    cont = BoundedKDE(points, 450.0, 12_200.0, 20_000.0)
    dist = Mixture([PointMass(12_200.0), cont], [atom_probability, 1 - atom_probability],
                   name="fleet")
    path = tmp_path / "fleet.json"
    save_distribution(dist, path)
    out_dir = tmp_path / "design"
    assert main(["design", "run", "--dist", str(path), "--mass-nodes", "8", "--starts", "1",
                 "--no-progress", "--json", "--out", str(out_dir)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["problem"]["distribution"]["mean_kg"] == pytest.approx(dist.mean(), rel=1e-12)
    assert out["problem"]["distribution"]["std_kg"] == pytest.approx(dist.std(), rel=1e-12)
    _, stats = independent_model
    road = RoadSpectrum()
    base = load_preset("table1")
    optimum = load_preset(out_dir / "design.toml")
    for label, params, reported in (("baseline", base, out["baseline"]["statistics"]),
                                    ("optimum", optimum, out["statistics"])):
        mean, std = stats(params, dist, road)
        assert reported["wk_rms_mean_mps2"] == pytest.approx(mean, rel=1e-3), label
        assert reported["wk_rms_std_mps2"] == pytest.approx(std, rel=1e-2), label
