"""Dropping parts into the bin with MuJoCo."""

import numpy as np

from service.core.geometry import make_transform
from training.data.generate import SET_CODES, split_of
from training.sim.parts import catalogue, part_set
from training.sim.physics import drop, settle_in_place

BIN = (0.6, 0.4, 0.23)


def test_catalogue_has_the_paper_sized_sets_with_distinct_shapes():
    sets = catalogue()
    assert len(sets["known"]) >= 37 and len(sets["novel"]) >= 15
    names = [p.name for s in sets.values() for p in s]
    assert len(names) == len(set(names))
    families = {name: {p.family for p in parts} for name, parts in sets.items()}
    assert not families["known"] & families["novel"]
    assert len(sets["calibration"]) >= 12  # families in neither: it measures unseen parts
    assert not families["calibration"] & (families["known"] | families["novel"])
    sizes = [max(p.extent_m) for s in sets.values() for p in s]
    assert min(sizes) <= 0.025 and max(sizes) >= 0.2  # from a washer to a 20 cm profile
    assert all(p.mass_kg > 0 for s in sets.values() for p in s)


def test_each_part_set_has_its_splits():
    splits = split_of("known", 100, 0, test_fraction=0.2, validation_fraction=0.1)
    assert (splits.count("test1"), splits.count("val"), splits.count("train")) == (20, 10, 70)
    assert split_of("novel", 5, 0, 0.2, 0.1) == ["test2"] * 5
    assert split_of("calibration", 5, 0, 0.2, 0.1) == ["calibration"] * 5
    assert set(SET_CODES) == set(catalogue())


def test_dropped_parts_come_to_rest_inside_the_bin():
    parts = list(part_set("known")[::3])
    rng = np.random.default_rng(4)
    settled = drop(parts, rng, BIN)
    assert settled.settled
    centres = settled.T_bin_parts[:, :3, 3]
    assert (np.abs(centres[:, 0]) < BIN[0] / 2).all() and (np.abs(centres[:, 1]) < BIN[1] / 2).all()
    assert (centres[:, 2] > 0).all() and (centres[:, 2] < BIN[2]).all()
    again = drop(parts, np.random.default_rng(4), BIN)
    np.testing.assert_array_equal(settled.T_bin_parts, again.T_bin_parts)


def test_a_part_resting_on_another_is_carried_by_it():
    known = {p.name: p for p in part_set("known")}
    parts = [known["box-long-160"], known["box-cube-40"]]
    poses = np.array(
        [make_transform(np.eye(3), np.array(c)) for c in ([0, 0, 0.02], [0.0, 0.0, 0.06])]
    )
    settled = settle_in_place(parts, poses, BIN)
    assert settled.supports[0, 1] and not settled.supports[1, 0]
    weight = parts[1].mass_kg * 9.81
    assert abs(settled.load_n[0] - weight) < 0.2 * weight
    assert np.abs(settled.T_bin_parts[:, :3, 3] - poses[:, :3, 3]).max() < 0.005
