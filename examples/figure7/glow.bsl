// Figure 7's beams: physically-based, a little brighter towards their tips.
shader glow(float gain = 1.0 [[ interactive ]])
{
    ft *= gain;
}
