"""multiprox: socially compliant crowd navigation with proxemics-based rewards."""
__version__ = "0.1.0"
