"""Car-following calibration: recovers known parameters, split by pair, TOML output, input errors."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from prediction.calibrate import (
    PairSet,
    calibrate,
    load_pairs,
    seed_law,
    simulate_spacing,
    windows,
    write_params_toml,
)
from prediction.guards import DataFormatError
from vehicle_models.config import dataclass_from_mapping, load_toml
from vehicle_models.drivers import IDMParams
from vehicle_models.maneuvers import CarFollowingParams

TRUE = CarFollowingParams(c1=3.0, c2=1.0, c_d=0.2, c_p=0.6)


def _synthetic_pairs(n_pairs=8, n=200, dt=0.1, seed=0) -> PairSet:
    """Followers driven by the seed's law with TRUE behind leaders with random speed profiles."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    vl = np.clip(8.0 + np.cumsum(rng.normal(0, 0.15, (n_pairs, n)), axis=1), 1.0, 20.0)
    xl = 40.0 + np.concatenate(
        [np.zeros((n_pairs, 1)), np.cumsum(0.5 * (vl[:, 1:] + vl[:, :-1]) * dt, axis=1)], 1
    )
    ll = np.full(n_pairs, 4.5)
    stub = PairSet(
        tuple(f"p{i}" for i in range(n_pairs)),
        np.zeros((n_pairs, n)),
        np.full((n_pairs, n), 8.0),
        xl,
        vl,
        ll,
        np.full(n_pairs, n),
        dt,
    )
    stub.x[:, 0] = xl[:, 0] - ll - 20.0
    spacing = simulate_spacing(stub, seed_law(TRUE))
    x = xl - ll[:, None] - spacing
    v = np.gradient(x, t, axis=1)
    v[:, 0] = 8.0
    return PairSet(stub.ids, x, v, xl, vl, ll, stub.n, dt, "synthetic")


def test_simulation_reproduces_its_own_data():
    pairs = _synthetic_pairs()
    sim = simulate_spacing(pairs, seed_law(TRUE))
    np.testing.assert_allclose(sim, pairs.spacing, atol=1e-9)  # m


@pytest.mark.slow
def test_calibration_recovers_known_parameters_on_held_back_pairs(tmp_path):
    pairs = _synthetic_pairs()
    res = calibrate(pairs, test_fraction=0.25, seed=1, max_iter=150)
    assert set(res["split"]["train_pairs"]).isdisjoint(res["split"]["test_pairs"])
    rmse = res["spacing_rmse"]
    assert rmse["seed_law"]["test_rmse_m"] < 0.3  # m: the data was made by this law
    assert rmse["seed_law"]["test_rmse_m"] < rmse["constant_speed"]["test_rmse_m"] / 5
    assert res["car_following"]["c2"] == pytest.approx(TRUE.c2, abs=0.15)  # s
    assert res["car_following"]["c1"] == pytest.approx(TRUE.c1, abs=1.0)  # m
    path = write_params_toml(res, tmp_path / "params.toml")
    doc = load_toml(path)
    cf = dataclass_from_mapping(CarFollowingParams, doc["car_following"], "params.toml")
    idm = dataclass_from_mapping(IDMParams, doc["idm"], "params.toml")
    assert cf.c2 == pytest.approx(res["car_following"]["c2"], abs=1e-5) and idm.v0 > 0
    assert doc["provenance"]["n_test_pairs"] == 2


def test_windows_restart_from_recorded_state():
    pairs = _synthetic_pairs(n_pairs=2, n=120)
    w = windows(pairs, 5.0)
    assert w.x.shape == (4, 51)  # 2 pairs × 2 windows of 50 steps
    np.testing.assert_allclose(w.x[1, 0], pairs.x[0, 50])


def test_pairs_file_errors(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("pair_id,time,local_y\n1,0,3\n")
    with pytest.raises(DataFormatError, match=r"line 1: missing column\(s\) v_vel"):
        load_pairs(bad)
    header = "pair_id,time,local_y,v_vel,preceding_local_y,preceding_length,preceding_vel\n"
    bad.write_text(header + "a,0,1,2,3,4,x\n")
    with pytest.raises(DataFormatError, match=r"line 2: column preceding_vel: 'x' is not a number"):
        load_pairs(bad)
    bad.write_text(header + "a,0.1,1,2,3,4,5\na,0.0,1,2,3,4,5\n")
    with pytest.raises(DataFormatError, match=r"line 3: pair a: time 0.0 is not after 0.1"):
        load_pairs(bad)


@pytest.mark.data
def test_real_pairs_slice(shared_data, tmp_path):
    src = shared_data / "ngsim_i80_pairs" / "pairs.csv"
    with src.open() as fh:
        head = list(itertools.islice(fh, 1500))  # the first few pairs
    path = tmp_path / "pairs.csv"
    path.write_text("".join(head))
    pairs = load_pairs(path)
    assert pairs.dt == pytest.approx(0.1)
    assert np.nanmin(pairs.spacing) > -3.0  # m: the reconstructed data barely overlaps
    law = seed_law(CarFollowingParams())
    sim = simulate_spacing(pairs, law)
    err = np.sqrt(np.nanmean((sim - pairs.spacing) ** 2))
    const = np.sqrt(np.nanmean((simulate_spacing(pairs, lambda g, v, vl: 0 * v) - pairs.spacing) ** 2))
    assert err < const  # the calibrated defaults beat a constant-speed follower
