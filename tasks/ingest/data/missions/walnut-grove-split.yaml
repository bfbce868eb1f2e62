# The paper's path-selection field test (Weekly et al. 2014, §IV-B) at the Sacramento River /
# Georgiana Slough fork: 10 of 30 drifters down the Georgiana Slough, 20 stay in the Sacramento.
name: walnut-grove-split
region: ../walnut_grove.yaml
date: 2026-06-03
assignments:
  east: 10    # into the Georgiana Slough
  west: 20    # down the Sacramento
