"""The station's Qualisys source against the fleet SITL's one stream of several bodies."""

from __future__ import annotations

import numpy as np

from links.mocap.qualisys import QualisysSource
from tests.support.waits import WAIT_S


def test_one_source_per_body_reads_its_own_vehicle_and_an_untracked_one_as_invalid(sitl, closing):
    s = sitl(
        *("--vehicles", "3", "--spacing", "0.75", "--profile", "ideal"),
        *("--fault-vehicle", "2", "--mocap-dropout", "0:1000"),  # v2 never seen
        *("--lockstep", "--lockstep-timeout", "0.01"),
    )
    assert s.endpoints.fields["vehicles"].count("#") == 3
    sources = {}
    for body in ("v1", "v2", "v3"):  # three clients at once, as a fleet's sessions
        source = closing(QualisysSource("127.0.0.1", s.endpoints.mocap_port, body))
        assert source.connect(WAIT_S), source.last_error
        sources[body] = source
    first = {body: src.wait_next(-1, WAIT_S) for body, src in sources.items()}
    later = {body: src.wait_next(first[body].frame + 3, WAIT_S) for body, src in sources.items()}
    for body, x_m in (("v1", 0.0), ("v3", 1.5)):
        assert later[body].valid
        np.testing.assert_allclose(later[body].position_m, [x_m, 0.0, 0.0], atol=1e-6)
    assert not first["v2"].valid and not later["v2"].valid
    assert np.all(np.isnan(later["v2"].position_m))
