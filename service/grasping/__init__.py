"""A preprocessed scene -> affordance scores (ONNX networks or the non-learned baseline) ->
ranked 6-DoF tool poses; model cards; pictures of the grasps."""
