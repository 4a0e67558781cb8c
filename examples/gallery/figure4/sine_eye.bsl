// Figure 4, third column: banded, non-physical fall-off towards the eye.
//   fe(z) = sigma_t |sin(z)|
shader figure4_sine_eye(
    float gain = 4 [[ string help = "scale of the bands (sigma_t |sin z| is small)",
                      float min = 0, float max = 20 ]],
)
{
    fe = gain * sigma_t * abs(sin(z));
}
