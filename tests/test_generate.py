"""The spot-light beam generator: directions, power, lengths, determinism, errors."""
from __future__ import annotations

import math

import numpy as np
import pytest

from beamsl.base.diagnostics import BeamslError
from beamsl.generation.spot import spot_light_beams

AXIS = np.array([0.3, -1.0, 0.2]) / np.linalg.norm([0.3, -1.0, 0.2])
POWER = np.array([6.0, 3.0, 1.5])


def _beams(count: int = 4096, cone: float = 0.6, **kw):
    kw.setdefault("max_length", 5.0)
    return spot_light_beams([1.0, 2.0, 3.0], AXIS * 7.0, cone, POWER, count, 0.02, **kw)


@pytest.mark.parametrize("cone", [0.05, 0.6, 1.5, 2.8])
def test_directions_are_uniform_in_solid_angle_inside_the_cone(cone: float) -> None:
    n = 4096
    b = _beams(n, cone)
    d = np.asarray(b.direction)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    c = d @ AXIS
    assert c.min() >= math.cos(cone) - 1e-12
    # uniform in solid angle: cos is uniform on [cos a, 1]
    assert abs(c.mean() - (1 + math.cos(cone)) / 2) < 1e-3 * (1 - math.cos(cone))
    assert abs((c ** 2).mean() - (1 + math.cos(cone) + math.cos(cone) ** 2) / 3) < 2e-3
    # stratified in cos: each of 16 equal-solid-angle bands holds n/16 directions
    bands = np.floor((1 - c) / (1 - math.cos(cone)) * 16).clip(0, 15)
    assert np.abs(np.bincount(bands.astype(int), minlength=16) - n / 16).max() <= 1
    # and even in azimuth: the transverse parts cancel
    transverse = d - c[:, None] * AXIS
    assert np.linalg.norm(transverse.mean(axis=0)) < 2e-3 * math.sin(min(cone, math.pi / 2))


def test_power_is_split_evenly_and_ids_count_up() -> None:
    b = _beams(1000)
    power = np.asarray(b.power)
    assert power.shape == (1000, 3)
    np.testing.assert_allclose(power, np.broadcast_to(POWER / 1000, (1000, 3)))
    np.testing.assert_allclose(power.sum(axis=0), POWER)
    assert np.array_equal(np.asarray(b.beam_id), np.arange(1000))
    np.testing.assert_allclose(np.asarray(b.start), np.broadcast_to([1.0, 2.0, 3.0], (1000, 3)))
    np.testing.assert_allclose(np.asarray(b.radius), 0.02)


def test_lengths_reach_the_medium_box() -> None:
    # light at the centre of a cube of half-size 2 pointing +z with a 30 degree cone:
    # every beam leaves through the +z face, at 2 / cos(angle to the axis)
    b = spot_light_beams([0.0, 0.0, 0.0], [0, 0, 1], math.radians(30), POWER, 500, 0.01,
                         bounds=([-2, -2, -2], [2, 2, 2]))
    d, length = np.asarray(b.direction), np.asarray(b.length)
    np.testing.assert_allclose(length, 2.0 / d[:, 2], rtol=1e-12)
    # an off-centre light in a flat box: every end lies on the box surface
    lo, hi = np.array([-1.0, -0.5, -3.0]), np.array([4.0, 0.7, 2.0])
    b = spot_light_beams([0.5, 0.1, -1.0], [1, 0.3, 0.5], 1.2, POWER, 800, 0.01,
                         bounds=(lo, hi))
    ends = np.asarray(b.start) + np.asarray(b.length)[:, None] * np.asarray(b.direction)
    assert np.all(ends >= lo - 1e-9) and np.all(ends <= hi + 1e-9)
    on_wall = np.minimum(np.abs(ends - lo), np.abs(ends - hi)).min(axis=1)
    assert on_wall.max() < 1e-9


def test_length_caps() -> None:
    b = _beams(64, max_length=None, sigma_t=[0.5, 0.25, 2.0])
    np.testing.assert_allclose(np.asarray(b.length), -math.log(1e-9) / 0.25)
    b = spot_light_beams([0.0, 0.0, 0.0], [0, 0, 1], 0.3, POWER, 64, 0.01,
                         bounds=([-2, -2, -2], [2, 2, 2]), max_length=1.5)
    np.testing.assert_allclose(np.asarray(b.length), 1.5)


def test_deterministic_by_seed() -> None:
    a = np.asarray(_beams(256, seed=7).direction)
    b = np.asarray(_beams(256, seed=7).direction)
    c = np.asarray(_beams(256, seed=8).direction)
    assert np.array_equal(a, b)
    assert np.abs(a - c).max() > 1e-3


BAD = [
    ({"count": 0}, "count"),
    ({"count": 2.5}, "count"),
    ({"count": True}, "count"),
    ({"cone_angle": 0.0}, "cone_angle"),
    ({"cone_angle": math.pi}, "cone_angle"),
    ({"cone_angle": float("nan")}, "cone_angle"),
    ({"position": [0.0, float("inf"), 0.0]}, "position[1]"),
    ({"direction": [0.0, 0.0, 0.0]}, "direction"),
    ({"direction": [0.0, float("nan"), 1.0]}, "direction[1]"),
    ({"power": [1.0, 2.0]}, "power"),
    ({"power": [1.0, float("inf"), 1.0]}, "power[1]"),
    ({"power": [1.0, -1.0, 1.0]}, "power"),
    ({"radius": 0.0}, "radius"),
    ({"radius": float("nan")}, "radius"),
    ({"max_length": -1.0}, "max_length"),
    ({"max_length": None}, "bounds, max_length or sigma_t"),
    ({"max_length": None, "sigma_t": [0.1, 0.0, 0.2]}, "sigma_t"),
    ({"sigma_t": [0.1, float("nan"), 0.2]}, "sigma_t[1]"),
    ({"bounds": ([1, -1, -1], [-1, 1, 1])}, "'bounds' min[0]"),
    ({"bounds": ([-1, -1, -1], [1, 1, 1]), "position": [0.0, 2.0, 0.0]}, "position[1]"),
    ({"seed": 1.5}, "seed"),
    ({"seed": -1}, "'seed' must be an integer >= 0"),
    ({"seed": True}, "seed"),
    ({"count": 2 ** 31}, "'count' must be an integer in 1..2147483647"),
    ({"radius": True}, "'radius' must be a number"),
    ({"cone_angle": "x"}, "'cone_angle' must be a number"),
    ({"cone_angle": 10 ** 400}, "'cone_angle' must be a number"),
    ({"power": "bright"}, "'power' must be 3 numbers"),
    ({"bounds": 5}, "'bounds' must be (min, max)"),
    ({"bounds": [[1]]}, "'bounds' must be (min, max)"),
    ({"bounds": "x"}, "'bounds' must be (min, max)"),
    # 2^31 - 1 beams need ~1 TiB: refused before anything is allocated, on any machine
    ({"count": 2 ** 31 - 1}, "'count': generating and rendering 2147483647 beams needs ~1024 GiB of memory"),
]


@pytest.mark.parametrize("change, field", BAD)
def test_bad_input_names_the_field(change: dict, field: str) -> None:
    args = {"position": [0.0, 0.0, 0.0], "direction": [0, 0, 1], "cone_angle": 0.5,
            "power": [1.0, 1.0, 1.0], "count": 10, "radius": 0.1, "max_length": 3.0}
    args.update(change)
    with pytest.raises(BeamslError) as err:
        spot_light_beams(**args, where="lights[2]")
    assert field in err.value.message
    assert err.value.where == "lights[2]"
