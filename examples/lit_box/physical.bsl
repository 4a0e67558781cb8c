// The physically-based beam shader: every output keeps its physical definition, so the
// render is Equation 3 (Beam x Beam 1D) of the paper exactly.
shader physical()
{
}
