// Beam kernels k_r(u): 1D, normalised so that the integral over u in [-r, r] is 1.
#pragma once

float kernel_box(float dist, float r)
{
    return dist < r ? 1.0 / (2.0 * r) : 0.0;
}

float kernel_epanechnikov(float dist, float r)
{
    float x = dist / r;
    return dist < r ? 0.75 / r * (1.0 - x * x) : 0.0;
}

// The scene's kernel (render option "kernel"); specialisation folds the branch away.
float beam_kernel(float dist, float r)
{
    if (kernel_model == KERNEL_EPANECHNIKOV)
        return kernel_epanechnikov(dist, r);
    return kernel_box(dist, r);
}
