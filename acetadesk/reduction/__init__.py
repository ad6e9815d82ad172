"""Mirror template and virtual reduction: the healthy side mirrored as a guide, the fragments put back."""
