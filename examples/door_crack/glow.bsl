// The door crack's beams: physical attenuation, faded out over their last half so they
// end softly, scaled by the generator's animated 'flicker'.
shader glow(
    float gain = 1.0 [[ interactive ]],
    attribute float flicker = 1,
)
{
    fb *= 1 - smoothstep(0.5 * length, length, v);
    ft *= gain * flicker;
}
