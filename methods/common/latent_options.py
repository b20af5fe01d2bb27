"""The ``latent_scale`` option shared by VQActFlow and Discrete Policy (methods/common/latent.py); a
light module (no torch), so the methods' options validate without building a model."""
from __future__ import annotations

LATENT_SCALES = ("codebook_rms", "none")
LATENT_SCALE_HELP = ("the scalar s that divides the code embeddings in the flow (training target z_q / s, "
                     "posterior means over E / s, nearest code at the end; methods/common/latent.py): "
                     "codebook_rms = the codebook's rms, so codes have unit rms per dimension against N(0, I) "
                     "noise; none = s = 1 (the default: measured, docs/protocol.md)")
