"""Fuzzed replies and files for every parser the drivers have: the result is a value or
the device's own typed error, never another exception (bounded: a few hundred examples
each, so the suite stays fast). The MT-SICS, SBI, caliper and ``.pm3n`` parsers have
their own fuzz tests beside their protocol tests; this module covers the SCPI replies of
the lamp and radiometer, the ``.sl1`` reader, and the ``.pm3n`` header's settings, which
once read as 1e38 s of exposure or −1 mm of layer height from a mutated file."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pmt_lab.drivers import scpi
from pmt_lab.drivers.errors import DeviceError, LampError, PrinterFileError, RadiometerError
from pmt_lab.drivers.printer.anycubic import (
    PLAUSIBLE_SETTINGS,
    PhotonLayer,
    read_photon,
    write_photon,
)
from pmt_lab.drivers.printer.profiles import get_profile
from pmt_lab.drivers.printer.sl1 import read_sl1, write_sl1

FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
SCPI_ALPHABET = st.sampled_from(list("0123456789+-.eE, ONFonf\t\r\n") + ["9.9E37", "NAN", "INF"])
REPLIES = st.one_of(st.text(max_size=60), st.lists(SCPI_ALPHABET, max_size=24).map("".join))


@FUZZ
@given(REPLIES)
def test_scpi_replies_give_a_value_or_the_instruments_error(reply: str) -> None:
    for error_type in (LampError, RadiometerError):
        for parse in (scpi.parse_float, scpi.parse_bool, scpi.parse_error, scpi.parse_identity):
            try:
                value = parse(reply, error_type)
            except error_type:
                continue
            if parse is scpi.parse_float:
                assert isinstance(value, float) and math.isfinite(value)


def _pm3n() -> bytes:
    profile = get_profile("photon-mono-2")
    image = np.zeros(profile.shape, dtype=np.uint8)
    image[100:400, 200:900] = 255
    return write_photon(profile, [PhotonLayer(image, 85.0)])


PM3N = _pm3n()


@FUZZ
@given(
    st.lists(
        st.tuples(st.integers(0, 200), st.binary(min_size=4, max_size=4)), min_size=1, max_size=3
    )
)
def test_mutated_job_headers_are_refused_or_plausible(mutations: list[tuple[int, bytes]]) -> None:
    data = bytearray(PM3N)
    for offset, word in mutations:
        at = min(len(data) - 4, 48 + 4 * offset)
        data[at : at + 4] = word
    try:
        job = read_photon(bytes(data), validate_layers=False)
    except DeviceError as exc:
        assert isinstance(exc, PrinterFileError)
        return
    for name, (low, high) in PLAUSIBLE_SETTINGS.items():
        assert low <= getattr(job, name) <= high, name
    assert job.layer_height > 0
    for layer in job.layers:
        assert 0 <= layer.exposure_time <= 3600 and 0 <= layer.layer_height <= 100


def _sl1() -> bytes:
    profile = get_profile("photon-mono-2")
    image = np.zeros(profile.shape, dtype=np.uint8)
    image[10:40, 10:90] = 255
    return write_sl1(profile, [image], exposure_time=85.0)


SL1 = _sl1()


@FUZZ
@given(st.lists(st.tuples(st.integers(0, len(SL1) - 1), st.integers(0, 255)), max_size=6))
def test_mutated_sl1_archives_parse_or_raise_typed(mutations: list[tuple[int, int]]) -> None:
    data = bytearray(SL1)
    for offset, value in mutations:
        data[offset] = value
    try:
        job = read_sl1(bytes(data))
    except PrinterFileError:
        return
    assert math.isfinite(job.exposure_time) and math.isfinite(job.layer_height)


@FUZZ
@given(st.binary(max_size=400))
def test_random_bytes_are_not_a_job(data: bytes) -> None:
    for read in (read_sl1, lambda raw: read_photon(raw, validate_layers=False)):
        try:
            read(data)
        except PrinterFileError:
            continue
