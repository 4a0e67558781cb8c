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

color physical_fe()
{
    return exp(-sigma_t * z);
}

// inv_sin_theta is the bounded 1/sin(theta) of docs/geometry.md.
color physical_ff()
{
    return sigma_s * phase(cos_theta) * inv_sin_theta;
}
