"""Offline jobs behind the commands: dataset build, LSTM training and evaluation with their
figures, the physics model's description, and the machine check (``rths doctor``)."""
