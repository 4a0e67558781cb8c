// Figure 8 of the paper: light "pouring out of" a door crack and a keyhole.  No light and
// no room behind the door are simulated: particles spread along the crack's curves
// (crack.obj) become beams aimed away from where the light would be, with jittered,
// slowly drifting starts and a flicker the render shader reads.
generator crack(
    vector light = vector(-2.5, 2.5, -9.0) [[ string help = "where the unseen light is" ]],
    float reach = 4.5 [[ string help = "mean beam length" ]],
    float spread = 0.04 [[ string help = "jitter of the beams' directions" ]],
    float drift = 0.015 [[ string help = "how far the starts wander over time" ]],
    attribute float flicker = 1 [[ string help = "per-beam brightness, animated" ]],
)
{
    vector wander = vector(snoise(vector(particle * 0.37, time * 0.5, 0)),
                           snoise(vector(0, particle * 0.37, time * 0.5)), 0);
    start = P + 0.004 * rand_sphere(0) + drift * wander;
    dir = normalize(normalize(P - light) + spread * rand_sphere(2));
    length = reach * (0.5 + rand(4));
    radius = 0.012 + 0.03 * rand(5);
    power = color(1.0, 0.78, 0.5) * 0.006 * (1 + 1.5 * rand(6));
    flicker = 0.75 + 0.25 * noise(time * 3 + rand(7) * 40);
    if (rand(8) < 0.08)
        drop = true;
}
