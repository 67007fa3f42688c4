"""The operator console at /console: the cells and their success rates, each request as the
service saw it (picture, depth, a rotatable 3D view of the bin-frame cloud with the grasps),
pick feedback, statistics, and commissioning a cell from an uploaded scene. Server-side
templates, plotly.js served from the plotly package: nothing is fetched from the internet."""
