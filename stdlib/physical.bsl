// The physically-based definitions of Equation 8's four functions, which together give
// Equation 3 (Beam x Beam 1D).  An output a shader does not define takes these values.
#pragma once
#include "kernels.bsl"
#include "phase.bsl"

color physical_ft()
{
    return power * beam_kernel(u, radius);
}

color physical_fb()
{
    return exp(-sigma_t * v);
}

// exp(-s z) averaged over a clipped chord, along which z + v grows with slope
// (1 - cos_theta): exp(-s z) sinh(x)/x with x = s (1 - cos_theta) chord, written with exps
// of sums so it stays finite where sinh alone would overflow.
float chord_transmittance(float s, float zc, float x)
{
    return x < 1e-3 ? exp(-s * zc) * (1.0 + x * x / 6.0)
                    : (exp(x - s * zc) - exp(-x - s * zc)) / (2.0 * x);
}

// chord is 0 wherever Equation 3 applies as it stands (docs/geometry.md).
// Camera rays attenuate only inside the medium's box: from medium_entry on.
color physical_fe()
{
    float d = z - medium_entry;
    color t = exp(-sigma_t * d);
    if (chord > 0.0) {
        float k = (1.0 - cos_theta) * chord;
        t = color(chord_transmittance(sigma_t.r, d, sigma_t.r * k),
                  chord_transmittance(sigma_t.g, d, sigma_t.g * k),
                  chord_transmittance(sigma_t.b, d, sigma_t.b * k));
    }
    return t;
}

// fb * fe of the definitions above in one: exp(-sigma_t (v + z)), with fe's average over a
// clipped chord.  The render kernel uses it where a shader keeps both (it saves three exps).
color physical_transmittance()
{
    float d = v + z - medium_entry;
    color t = exp(-sigma_t * d);
    if (chord > 0.0) {
        float k = (1.0 - cos_theta) * chord;
        t = color(chord_transmittance(sigma_t.r, d, sigma_t.r * k),
                  chord_transmittance(sigma_t.g, d, sigma_t.g * k),
                  chord_transmittance(sigma_t.b, d, sigma_t.b * k));
    }
    return t;
}

// inv_sin_theta is Equation 3's 1/sin(theta), made exact for clipped chords (docs/geometry.md).
color physical_ff()
{
    return sigma_s * phase(cos_theta) * inv_sin_theta;
}
