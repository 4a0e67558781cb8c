// The physically-based shader: every output keeps its physical definition, so the render
// is Equation 3 (Beam x Beam 1D) exactly.  The left column of every gallery row.
shader physical()
{
}
