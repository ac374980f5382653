"""The LSTM numerical substructure: 2 inputs [F_ss, r] → 4 outputs [u_ss, a_body, v_body, v_bogie].

Modules (import them directly; this package imports nothing, so the real-time predictor loads
without torch):

- :mod:`~substructures.lstm.params` — :class:`LstmParams`, the hyper-parameters (config ``[lstm]``).
- :mod:`~substructures.lstm.architecture` — :class:`LstmArchitecture`, tensor names and shapes.
- :mod:`~substructures.lstm.normalisation` — per-feature z-score (seed eq. 9), fitted on train.
- :mod:`~substructures.lstm.network` — the torch module (stacked LSTM + linear head).
- :mod:`~substructures.lstm.train` — the seeded training loop (pure: no file I/O).
- :mod:`~substructures.lstm.predictor` — the O(1) stateful step for the real-time loop.
- :mod:`~substructures.lstm.kernels` — its compiled kernels (numba), with the feature and
  linear-path steps'.
- :mod:`~substructures.lstm.windowed` — the seed's windowed mode (re-run the last N inputs).
- :mod:`~substructures.lstm.synthetic` — a small linear quarter-car dataset for tests and demos.
"""
