"""dem-run: multi-sphere DEM (Hertz-Mindlin + JKR) of a soil bin and a moving planter mesh."""
