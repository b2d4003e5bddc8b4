"""Every driver, used as a context manager, is put safe and closed on the way out."""

from __future__ import annotations

import pytest

from pmt_lab.drivers.caliper import MitutoyoCaliper
from pmt_lab.drivers.dc2200 import ThorlabsDC2200
from pmt_lab.drivers.device import AsyncDevice
from pmt_lab.drivers.errors import LampError
from pmt_lab.drivers.mt_sics import MettlerToledoBalance
from pmt_lab.drivers.pm100 import ThorlabsPM100
from pmt_lab.drivers.sartorius import SartoriusBalance


class Recorder(AsyncDevice):
    def __init__(self, fail_safe: bool = False) -> None:
        self.calls: list[str] = []
        self.fail_safe = fail_safe

    async def open(self) -> None:
        self.calls.append("open")

    async def safe_state(self) -> None:
        self.calls.append("safe")
        if self.fail_safe:
            raise LampError("output did not switch off", "READBACK", "lamp")

    async def close(self) -> None:
        self.calls.append("close")


async def test_exit_puts_safe_then_closes_even_after_an_error_in_the_block() -> None:
    device = Recorder()
    with pytest.raises(RuntimeError):
        async with device as entered:
            assert entered is device
            raise RuntimeError("operator pulled the plug")
    assert device.calls == ["open", "safe", "close"]


async def test_a_failing_safe_state_still_closes_and_is_not_swallowed() -> None:
    device = Recorder(fail_safe=True)
    with pytest.raises(LampError, match="did not switch off"):
        async with device:
            pass
    assert device.calls == ["open", "safe", "close"]


@pytest.mark.parametrize(
    "driver",
    [MitutoyoCaliper, ThorlabsDC2200, MettlerToledoBalance, ThorlabsPM100, SartoriusBalance],
)
def test_every_driver_is_an_async_device(driver: type) -> None:
    assert issubclass(driver, AsyncDevice)
