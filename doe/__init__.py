"""doe: Plackett-Burman and Box-Behnken designs, effects, ANOVA and response surfaces."""
