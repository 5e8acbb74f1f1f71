"""The model layer: the URDF and the setup file, the named error parameters, the error-augmented chain kinematics, the rig, and the calibrated-URDF writer."""
