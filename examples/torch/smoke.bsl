// Figure 6 of the paper, the smoke: a second particle system, starting above the flame,
// rising higher and drifting with the wind; its chains are grey and widen as they rise.
generator smoke(
    float rise = 0.09 [[ string help = "height gained per chain vertex" ]],
    vector wind = vector(0.5, 0, -0.15) [[ string help = "drift at the top of the plume" ]],
    float sway = 0.45 [[ string help = "turbulence" ]],
    attribute float smoke = 1,
)
{
    float t = vertex / (vertices - 1.0);
    float k = rand(0) * 100;
    vector flow = vector(snoise(vector(k, 2 * t - 0.6 * time, 0)), 0,
                         snoise(vector(0, 2 * t - 0.6 * time, k)));
    start = P + vector(0, 0.45 + rise * vertex * (0.7 + 0.6 * rand(1)), 0)
            + 0.08 * rand_sphere(2) + sway * t * flow + wind * t * t;
    radius = 0.05 + 0.2 * t;
    power = color(0.5, 0.5, 0.55) * (1 - t) * 0.008 * smoothstep(0.0, 0.2, t);
    smoke = 1;
}
