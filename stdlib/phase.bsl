// Phase functions rho(cos theta), normalised over the sphere (integral over 4 pi = 1).
// theta is the scattering angle: between the light's direction and the direction to the eye.
#pragma once

float phase_isotropic()
{
    return 1.0 / (4.0 * PI);
}

// Henyey-Greenstein; g in (-1, 1), g > 0 scatters forward.
float phase_hg(float cos_t, float g)
{
    float d = 1.0 + g * g - 2.0 * g * cos_t;
    return (1.0 - g * g) / (4.0 * PI * d * sqrt(d));
}

// Schlick's approximation of Henyey-Greenstein; k in (-1, 1).
float phase_schlick(float cos_t, float k)
{
    float d = 1.0 - k * cos_t;
    return (1.0 - k * k) / (4.0 * PI * d * d);
}

float phase_rayleigh(float cos_t)
{
    return 3.0 / (16.0 * PI) * (1.0 + cos_t * cos_t);
}

// The medium's phase function (scene option medium.phase); specialisation folds the branch.
float phase(float cos_t)
{
    if (phase_model == PHASE_HG)
        return phase_hg(cos_t, phase_g);
    if (phase_model == PHASE_SCHLICK)
        return phase_schlick(cos_t, phase_g);
    if (phase_model == PHASE_RAYLEIGH)
        return phase_rayleigh(cos_t);
    return phase_isotropic();
}
