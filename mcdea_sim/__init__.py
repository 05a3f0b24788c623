"""The MCDEA device simulator's core: the model, integrators, signals,
scenes and studies, without ROS (``mcdea_ros`` wires it to ROS 2)."""

#: the package's version (setup.py and package.xml carry the same; a test checks)
__version__ = "0.1.0"
