"""Assimilation of drifter logs into the next flow estimate (docs/assimilation.md).

``parse`` (fix logs -> fixes + quarantine), ``qc`` (QARTOD flags), ``passive`` (drift-only
segments -> velocities with errors, superobservations), ``analysis`` (3D-Var correction of the
flow as a velocity streamfunction), ``feedback`` (the analysis in the forecast format; the next
day's corrected forecast), ``trajectory`` (CF ragged-array export), ``pipeline`` (steps 1-5 of a
day), ``twin`` (the twin experiment's truth, tracks and scores); ``collect`` pulls log chunks
from the gateway.
"""
