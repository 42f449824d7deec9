"""ti_vehsim: batch vehicle-dynamics simulation for motorsport design work, on Taichi."""

__version__ = "0.1.0"
