"""The measurement layer: measurement sets, their file formats, and simulation."""
