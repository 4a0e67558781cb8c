// The beamlight kind's prelude: the physically-based light a beam sample sends to surfaces.
// A sample stands for the interval [v, v + dv) of its beam; what scatters out of it is
// sigma_s times the integral of the beam's power over it, so a beam's samples sum to its
// scattered power whatever their spacing (docs/pbgi.md).
#pragma once
#include "phase.bsl"

// integral of exp(-s t) over [0, h): (1 - exp(-s h)) / s without its cancellation
float interval_integral(float s, float h)
{
    float x = s * h;
    if (x < 1e-4)
        return h * (1.0 - x * (0.5 - x / 6.0));
    return (1.0 - exp(-x)) / s;
}

color light_emit()
{
    color along = color(interval_integral(sigma_t.r, dv), interval_integral(sigma_t.g, dv),
                        interval_integral(sigma_t.b, dv));
    return sigma_s * power * exp(-sigma_t * v) * along;
}
