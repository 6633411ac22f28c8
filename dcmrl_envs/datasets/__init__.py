"""Offline dataset generators (Minari format), their checks and pictures. Needs ``pip install 'dcmrl[datasets]'``."""
