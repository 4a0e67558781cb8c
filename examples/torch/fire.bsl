// Figure 6 of the paper, the fire: one particle system whose particles rise from the
// torch's head along turbulent, time-dependent paths; each particle's path, sampled at
// its chain's vertices, becomes one curved beam whose power and width change along it.
generator fire(
    float rise = 0.055 [[ string help = "height gained per chain vertex" ]],
    float sway = 0.22 [[ string help = "turbulence across the flame" ]],
    float speed = 2.5 [[ string help = "how fast the turbulence moves up" ]],
    attribute float smoke = 0 [[ string help = "0: fire (the render shader reads it)" ]],
)
{
    float t = vertex / (vertices - 1.0);
    float k = rand(0) * 100;
    float up = rise * vertex * (0.6 + 0.8 * rand(1));
    float phase = 6 * t - speed * time;
    vector flow = vector(snoise(vector(k, phase, 0)), 0.3 * snoise(vector(k, 0, phase)),
                         snoise(vector(0, phase, k)));
    // the flame narrows towards its tip, where the turbulence takes over
    vector base = P + 0.06 * rand_sphere(2);
    start = vector(base[0] * (1 - t), base[1] + up, base[2] * (1 - t)) + sway * t * flow;
    radius = 0.025 + 0.05 * t * (1 - t);
    power = mix(color(1.0, 0.85, 0.45), color(0.95, 0.22, 0.03), t) * (1 - t * t) * 0.02;
    smoke = 0;
}
