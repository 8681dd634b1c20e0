"""iauv_toolbox: the vehicle-independent core of the I-AUV docking toolbox.

World frame NED, body frame x forward / y starboard / z down, SI units and radians
throughout. See ``iauv_toolbox.config`` for every tunable number.
"""

__version__ = "0.1.0"
