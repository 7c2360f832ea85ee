"""The published ladder's facts live in one record per variant, and agree with everything else."""

from __future__ import annotations

import pytest

import fadnet_nas
from fadnet_nas.cost.macs import fvcore_macs
from fadnet_nas.spec.published import PUBLISHED, markdown_table

from ..helpers import ROOT


@pytest.mark.parametrize("name", sorted(PUBLISHED))
def test_each_record_matches_its_spec_file_and_built_model(name):
    record, spec = PUBLISHED[name], fadnet_nas.variant(name)
    assert (spec.encoder_ratio, spec.decoder_ratio) == (record.encoder_ratio, record.decoder_ratio)
    model = fadnet_nas.build_model(spec)
    assert round(sum(p.numel() for p in model.parameters()) / 1e6, 2) == record.parameters_m


@pytest.mark.parametrize("name", ["fadnet-t", "fadnet-s"])
def test_the_recorded_macs_are_fvcores(name):
    report = fvcore_macs(fadnet_nas.build_model(fadnet_nas.variant(name)), 576, 960)
    assert round(report.gmacs, 2) == PUBLISHED[name].gmacs


@pytest.mark.parametrize("page", ["README.md", "docs/guide/specs.md"])
def test_the_documented_table_is_the_record(page):
    assert markdown_table() in (ROOT / page).read_text(encoding="utf-8")
