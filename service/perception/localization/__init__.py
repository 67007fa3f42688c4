"""Bin localization, one module per step: search (the rim and a first pose), bin_model (the
bin's surfaces), refine (ICP and measured sides), quality (the fit judged against the depth
images), localize (the hypotheses tried and the answer, or bin not found)."""
