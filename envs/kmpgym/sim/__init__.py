"""The simulation: the MuJoCo scene (``scene``: the Panda, the button, its guide), one
executed episode (``episode``: the native Rust runner or the NumPy ``reference``), and the
robot's kinematics (``panda``)."""
