"""The serial link on a pseudo-terminal (the fake motor controller's end of it)."""

from __future__ import annotations

from amphi_thrusters import protocol
from amphi_thrusters.fake import FakeMotorController
from amphi_thrusters.link import SerialLink


def test_a_port_that_is_gone_counts_write_errors_and_closes_quietly() -> None:
    controller = FakeMotorController(jets=4, max_n=3.0)
    with controller:
        link = SerialLink(controller.port)
        link.send(protocol.ARM)
        assert (link.frames, link.write_errors) == (1, 0)
    # the controller's end is closed: the next write fails and close's flush (tcdrain) raises termios.error inside
    link.send(protocol.ARM)
    assert link.write_errors == 1
    link.close()  # no exception: the layer's teardown must not end in a traceback
