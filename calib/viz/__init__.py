"""The viewer: a meshcat scene of the rig (robot, screen, beams, spots), live or as standalone HTML."""
