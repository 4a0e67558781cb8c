// Figure 1 of the paper (Tangled's revival scene): curvy beams that follow an artist's
// spiral and flower curves (curves.usda, as from Houdini) and slowly fill the room.  Each
// curve is one chain ("along_curves"); a chain grows along its curve with time, every
// curve starting a little later than the one before, and wavers as it goes.
generator grow(
    float duration = 4.0 [[ string help = "seconds for a curve to fill" ]],
    float stagger = 0.35 [[ string help = "how much later the last curve starts" ]],
    float waver = 0.06 [[ string help = "how far beams waver off their curves" ]],
    attribute float hue = 0.5 [[ string help = "per-beam colour mix for the render shader" ]],
)
{
    float grown = clamp(time / duration - stagger * rand(0), 0, 1);
    if (s > grown)
        drop = true;
    vector q = P * 1.5 + rand(1) * 10;
    start = P + waver * s * vector(snoise(q + time * 0.3), snoise(q + 17 - time * 0.3),
                                   snoise(q + 31));
    radius = width > 0 ? 0.5 * width : 0.04;
    power = Cd * 0.9;
    hue = rand(2);
}
