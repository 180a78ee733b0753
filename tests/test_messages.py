"""``messages.source_tdoa`` and ``tdoa_tracks`` make the very values their constructors make."""

from __future__ import annotations

import copy
import dataclasses
import pickle

import pytest

from service.messages import SourceTdoa, TdoaTracks, TrackState, source_tdoa, tdoa_tracks


def test_fast_constructors_match_the_dataclasses() -> None:
    fields = (1.5e-4, 2e-6, 0.75, TrackState.COASTING)
    made, want = source_tdoa(*fields), SourceTdoa(*fields)
    tracks, want_tracks = tdoa_tracks(7, 7 / 16000, (made,)), TdoaTracks(7, 7 / 16000, (want,))
    for got, ref in ((made, want), (tracks, want_tracks)):
        assert type(got) is type(ref)
        assert got == ref and hash(got) == hash(ref) and repr(got) == repr(ref)
        assert vars(got) == vars(ref) and list(vars(got)) == list(vars(ref))  # same key order
        assert pickle.loads(pickle.dumps(got)) == ref
        assert copy.deepcopy(got) == ref and dataclasses.asdict(got) == dataclasses.asdict(ref)
    with pytest.raises(dataclasses.FrozenInstanceError):
        made.tau_s = 0.0  # type: ignore[misc]
    # a field added to a dataclass must be added to its fast constructor too
    assert [f.name for f in dataclasses.fields(SourceTdoa)] == list(vars(made))
    assert [f.name for f in dataclasses.fields(TdoaTracks)] == list(vars(tracks))
