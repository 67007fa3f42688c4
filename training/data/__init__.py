"""Annotated datasets: generation, automatic labels, the annotation tools' formats, the 2D -> 3D
label conversion, labelled scenes, the preprocessing cache, statistics and pictures."""
