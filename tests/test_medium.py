"""The medium and Section 5: deducing sigma (and beam power) from two target colours."""
from __future__ import annotations

import numpy as np
import pytest

import beamsl
from beamsl.base.diagnostics import BeamslError

C1 = np.array([0.8, 0.5, 0.3])
C2 = np.array([0.4, 0.3, 0.25])


def from_target_colors(c1: object, c2: object, z: float = 0.0, **given: object
                       ) -> tuple[beamsl.Medium, np.ndarray]:
    """Section 5 at the canonical distance 1 (beamsl.deduce): the medium and beam power."""
    found = beamsl.deduce(c1, c2, 1.0, eye_distance=z, **given)
    return found.medium(), found.power


def test_equation_6_reproduces_the_target_colours() -> None:
    power, z = np.array([50.0, 50.0, 50.0]), 3.0
    med, phi = from_target_colors(C1, C2, power=power, z=z)
    st = med.sigma_t
    assert np.allclose(phi, power)
    assert np.allclose(med.sigma_s * phi * np.exp(-st * z), C1, rtol=1e-12)
    assert np.allclose(med.sigma_s * phi * np.exp(-st * z) * np.exp(-st), C2, rtol=1e-12)


def test_equation_7_with_albedo_solves_for_power() -> None:
    med, phi = from_target_colors(C1, C2, albedo=0.7, z=1.5)
    assert np.allclose(med.sigma_s / med.sigma_t, 0.7)
    assert np.allclose(med.sigma_s * phi * np.exp(-med.sigma_t * 1.5), C1)


def test_rendered_beam_has_the_target_gradient() -> None:
    """A beam perpendicular to the view at distance z: the physical render's ratio between
    v = 1 and v = 0 is C2/C1, and its value at the start is C1 * rho * k(0) (Eq. 4 omits
    the constant phase and kernel factors)."""
    z = 4.0
    power = np.array([200.0, 200.0, 200.0])
    med, phi = from_target_colors(C1, C2, power=power, z=z)
    cam = beamsl.Camera(position=(0, 0, z), look_at=(0, 0, 0), fov=40, width=201, height=3)
    r = 0.01
    beams = beamsl.Beams(start=[[-1.0, 0, 0]], direction=[[1, 0, 0]], length=[4.0],
                         radius=[r], power=[phi])
    sh = beamsl.compile("shader physical() { }")
    img = beamsl.render(sh, beams, cam, med, backend="interp").image[1]
    xs = cam.ray_directions()[1][:, 0] / cam.ray_directions()[1][:, 2] * -z
    at = lambda x: img[np.argmin(np.abs(xs - x))]  # noqa: E731
    # pixels at world x = 0 and x = 1 are v = 1 and v = 2 along the beam; the eye distance
    # differs from z slightly off-centre, so compare at the centre pixel against Eq. 5
    centre = at(0.0)
    expected = C1 * np.exp(-med.sigma_t * 1.0) * (1 / (4 * np.pi)) * (0.75 / r)
    assert np.allclose(centre, expected, rtol=1e-3)


def test_bad_targets_are_rejected() -> None:
    with pytest.raises(BeamslError, match="C2 < C1"):
        from_target_colors(C2, C1, power=1.0)
    with pytest.raises(BeamslError, match="exactly one"):
        from_target_colors(C1, C2)
    with pytest.raises(BeamslError, match="not finite"):
        beamsl.Medium(sigma_s=[np.nan, 0, 0])
    with pytest.raises(BeamslError, match="phase"):
        beamsl.Medium(phase="hgg")
    with pytest.raises(BeamslError, match="g must be"):
        beamsl.Medium(phase="hg", g=1.0)
