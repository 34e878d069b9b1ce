"""The paper's MSD and manipulability experiments: their numbers, on small versions."""

from __future__ import annotations

import numpy as np
import pytest

from kmpgym.experiments import manipulability, msd


@pytest.fixture(scope="module")
def msd_result(tmp_path_factory):
    return msd.run(n_demos=4, steps=60, seed=1, out=tmp_path_factory.mktemp("msd"))


def test_msd_outputs_are_spd_and_adaptation_meets_start_and_end(msd_result):
    for entry in msd_result["accuracy"].values():
        assert entry["kmp"]["all_spd"] and entry["gmr"]["all_spd"]
        assert entry["kmp"]["min_eigenvalue"] > 0
    a = msd_result["adaptation"]
    assert a["all_spd"]
    assert a["start_error_affine_invariant"] < 1e-3 and a["end_error_affine_invariant"] < 1e-3


def test_msd_kernel_variance_trap_and_claims(msd_result):
    acc = msd_result["accuracy"]
    # σf² = 1 (the paper's setting) against the data scale: the Riemannian KMP is far off...
    paper = acc["paper/force/riemannian"]["kmp"]["mean_distance"]["log_euclidean"]
    scaled = acc["scaled_sigma_f2/force/riemannian"]["kmp"]["mean_distance"]["log_euclidean"]
    assert paper > 2 * scaled
    # ...and with σf² scaled to the data the paper's claims hold: Riemannian beats Cholesky.
    assert msd_result["claims"]["scaled_sigma_f2"]["riemannian_more_accurate_than_cholesky"]
    gmr = acc["scaled_sigma_f2/time/riemannian"]["gmr"]["mean_distance"]["log_euclidean"]
    kmp = acc["scaled_sigma_f2/time/riemannian"]["kmp"]["mean_distance"]["log_euclidean"]
    assert kmp <= 1.1 * gmr


def test_msd_is_deterministic():
    a = msd.run(n_demos=3, steps=40, seed=2)
    b = msd.run(n_demos=3, steps=40, seed=2)
    assert a["accuracy"] == b["accuracy"]


@pytest.fixture(scope="module")
def manip_result(tmp_path_factory):
    return manipulability.run(steps=40, seed=0, out=tmp_path_factory.mktemp("manip"))


def test_manipulability_tracking_beats_plain_tracking(manip_result):
    assert manip_result["demos_all_spd"]
    for name, s in manip_result["scenarios"].items():
        assert s["desired_all_spd"], name
        assert s["tracking"]["mean_jbld"] < s["no_tracking"]["mean_jbld"], name
        assert s["tracking"]["path_error_max"] < 5e-3, name


def test_desired_profile_passes_through_the_via_ellipsoids(manip_result):
    for name, s in manip_result["scenarios"].items():
        if name.startswith("via") or name.startswith("new"):
            assert np.max(s["via_error_of_desired_profile"]) < 1e-2, name
