"""Deployment of policies to the fleet (ROADMAP item 1).

This package will hold the signed binary policy-file packaging and its publication to the shore
gateway. Today's policy datasets (``tasks.solve.policy``) already carry every field the policy
file needs: grid georeference, CRS, tide phase and validity window, thresholds, ā/b̄, version.
"""
