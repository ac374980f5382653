"""The simulated rig's load cell."""

from __future__ import annotations

import numpy as np
import pytest

from substructures.params import LoadCellParams
from substructures.rig.simulated import LoadCell


def test_load_cell_noise_and_quantisation() -> None:
    snr = LoadCellParams(snr_db=60.0, full_scale_n=10e3)
    assert snr.noise_rms == pytest.approx(10.0)
    clean, noisy = LoadCell(LoadCellParams()), LoadCell(snr)
    d = [noisy.measure(50.0)[0] - clean.measure(50.0)[0] for _ in range(4000)]
    assert np.std(d) == pytest.approx(10.0, rel=0.05)
    rig = LoadCell(LoadCellParams(adc_bits=12, full_scale_n=8192.0))
    forces = [rig.measure(3000.0 * np.sin(k / 30))[0] for k in range(300)]
    assert np.allclose(np.array(forces) / 4.0, np.round(np.array(forces) / 4.0))  # 2·8192/2¹²
    assert rig.measure(9000.0) == (8192.0, True)  # clipped to full scale
    assert LoadCell(snr, ideal=True).noise_rms == 0.0
