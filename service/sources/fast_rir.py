"""Room impulse responses for a moving receiver in a shoebox, fast, and the block convolver.

In a shoebox the image sources of a point source do not depend on the receiver. ``FastRirs``
asks pyroomacoustics for the images (positions and damping) once per source, drops the
faintest ones (``prune_energy``: fraction of the reflected energy, judged at the room centre),
and then per receiver pose only recomputes distances, delays and gains, vectorised.

Each image contributes ``damping / dist`` times a fractional-delay filter at
``dist / c * fs + 40`` samples, the filter of pyroomacoustics: an 81-tap Hann-windowed sinc
(40 samples of latency included, as pyroomacoustics does). The filter's dependence on the
fractional delay f is a polynomial in (f - 1/2) (a Farrow structure, degree ``FARROW_DEGREE``,
fitted once): the RIR is then the sum over powers p of (impulse train weighted by
(f - 1/2)^p) convolved with coefficient filter p, done with one batch of FFTs. A 10 Hz
second-order Butterworth high-pass run forwards and backwards follows, as in pyroomacoustics.

Each update reuses per-instance scratch arrays (the trains are laid out already zero-padded
to the FFT length): the same operations as before, so the RIRs are bit-identical to the
straightforward rendering.

``BlockConvolver`` renders blocks by uniformly partitioned overlap-save: the RIRs are cut into
block-long partitions whose spectra (FFT size ~2 blocks) multiply a frequency-domain delay line
of the last input frames, so a block costs one short FFT per source and microphone instead of
FFTs of the whole history. When the RIRs change it renders the block with the old and the new
RIRs and crossfades (raised cosine) over the block, so the output stays continuous; with
constant RIRs it is a plain convolution (to rounding).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import fft as sfft
from scipy import signal as sps

from service.messages import FloatArray


@dataclass(frozen=True)
class SurfaceAbsorption:
    """Energy absorption coefficients [1] of a shoebox's surfaces: the four walls, the floor
    and the ceiling (real rooms differ most there: carpet, an acoustic ceiling)."""

    walls: float
    floor: float
    ceiling: float

    @property
    def least(self) -> float:
        """The least absorbing surface's coefficient (it sets the image order needed)."""
        return min(self.walls, self.floor, self.ceiling)

    def describe(self) -> str:
        return f"walls {self.walls:g}, floor {self.floor:g}, ceiling {self.ceiling:g}"


# Every surface alike (the paper's gamma) or per surface.
Absorption = float | SurfaceAbsorption


def pra_materials(absorption: Absorption) -> object:
    """The ``materials`` argument of ``pyroomacoustics.ShoeBox`` for ``absorption``."""
    import pyroomacoustics as pra

    if not isinstance(absorption, SurfaceAbsorption):
        return pra.Material(absorption)
    walls = {side: pra.Material(absorption.walls) for side in ("east", "west", "north", "south")}
    return {**walls, "floor": pra.Material(absorption.floor),
            "ceiling": pra.Material(absorption.ceiling)}


FDL = 81  # taps of the fractional-delay filter (pyroomacoustics' frac_delay_length)
FDL2 = FDL // 2
FARROW_DEGREE = 5  # max tap error 1.1e-4 (pyroomacoustics' own sinc table: ~4e-4)


def _delay_taps(frac: FloatArray) -> FloatArray:
    """Fractional-delay filter taps (len(frac), FDL) for fractional delays ``frac`` in [0, 1)."""
    k = np.arange(FDL)
    hann = 0.5 - 0.5 * np.cos(2 * np.pi * k / (FDL - 1))
    return hann * np.sinc(k[None, :] - FDL2 - np.asarray(frac)[:, None])


def _farrow_coefficients(degree: int = FARROW_DEGREE) -> FloatArray:
    """C (degree + 1, FDL) with taps(f) ~= sum_p C[p] (f - 1/2)^p, least squares on [0, 1]."""
    f = np.linspace(0.0, 1.0, 401)
    basis = np.vander(f - 0.5, degree + 1, increasing=True)
    coef, *_ = np.linalg.lstsq(basis, _delay_taps(f), rcond=None)
    return coef


def image_sources(
    room_size: tuple[float, float, float],
    source: FloatArray,
    absorption: Absorption,
    max_order: int,
    fs: int,
) -> tuple[FloatArray, FloatArray]:
    """Images of one source: positions (3, n) [m] and damping (n,) [1], from pyroomacoustics."""
    import pyroomacoustics as pra

    room = pra.ShoeBox(
        list(room_size),
        fs=fs,
        materials=pra_materials(absorption),
        max_order=max_order,
        air_absorption=False,
        ray_tracing=False,
    )
    room.add_source(list(source))
    room.add_microphone_array(np.array(room_size, dtype=float)[:, None] / 2)
    room.image_source_model()
    visible = room.visibility[0][0, :].astype(bool)
    src = room.sources[0]
    return np.array(src.images[:, visible], dtype=float), np.array(src.damping[0, visible])


def _prune(
    images: FloatArray, damping: FloatArray, centre: FloatArray, prune_energy: float
) -> tuple[FloatArray, FloatArray]:
    """Drop the faintest images whose summed energy at ``centre`` is <= prune_energy of all."""
    amp2 = (damping / np.linalg.norm(images - centre[:, None], axis=0)) ** 2
    order = np.argsort(amp2)
    dropped = np.cumsum(amp2[order]) <= prune_energy * amp2.sum()
    keep = np.sort(order[~dropped])
    return images[:, keep], damping[keep]


@dataclass
class _TrainBuffers:
    """Scratch of ``FastRirs._trains`` for one number of receivers (N = all images)."""

    dist: FloatArray  # (n_mics, N) [m]
    u: FloatArray  # (n_mics, N) fractional delay - 1/2
    cell: npt.NDArray[np.int64]  # (n_mics, N) flat index of each image's sample in trains
    row_start: npt.NDArray[np.int64]  # (n_mics, N) flat index of each image's row start
    trains: FloatArray  # (P + 1, n_mics * n_sources * nfft)


class FastRirs:
    """RIRs (n_mics, n_sources, length) for any receiver positions, images computed once.

    sources : (n_sources, 3) [m]; absorption : energy absorption [1] of every surface, or per
    surface (``SurfaceAbsorption``); fs [Hz];
    speed_of_sound [m/s]. ``length`` [samples] is fixed and covers every receiver in the room.
    """

    def __init__(
        self,
        room_size: tuple[float, float, float],
        sources: npt.ArrayLike,
        absorption: Absorption,
        max_order: int,
        fs: int,
        speed_of_sound: float,
        prune_energy: float = 1e-6,
    ) -> None:
        self.fs, self.c = fs, speed_of_sound
        centre = np.asarray(room_size, dtype=float) / 2
        images, damping, owner = [], [], []
        for s, src in enumerate(np.asarray(sources, dtype=float)):
            img, damp = image_sources(room_size, src, absorption, max_order, fs)
            img, damp = _prune(img, damp, centre, prune_energy)
            images.append(img)
            damping.append(damp)
            owner.append(np.full(damp.size, s))
        self.n_sources = len(images)
        self.n_images = tuple(int(d.size) for d in damping)
        self._images = np.ascontiguousarray(np.concatenate(images, axis=1))  # (3, N) all images
        self._norm2 = np.sum(self._images**2, axis=0)
        self._damping = np.concatenate(damping).astype(float)  # float32 -> float64 is exact
        self._owner = np.concatenate(owner)
        reach = float(np.linalg.norm(self._images - centre[:, None], axis=0).max())
        self.length = math.ceil((reach + float(np.linalg.norm(centre))) / self.c * fs) + FDL + 2
        self._nfft = sfft.next_fast_len(self.length + FDL, real=True)
        self._coef_spectra = sfft.rfft(_farrow_coefficients(), self._nfft, axis=1)  # (P+1, F)
        self._hpf = sps.butter(2, 10.0, "highpass", fs=fs, output="sos")
        self._work: dict[int, _TrainBuffers] = {}

    def _buffers(self, n_mics: int) -> _TrainBuffers:
        """Scratch arrays for ``n_mics`` receivers, allocated once (fresh ones cost page faults)."""
        if n_mics not in self._work:
            n_rirs = n_mics * self.n_sources
            first = (np.arange(n_mics)[:, None] * self.n_sources + self._owner) * self._nfft
            self._work[n_mics] = _TrainBuffers(
                dist=np.empty((n_mics, self._owner.size)),
                u=np.empty((n_mics, self._owner.size)),
                cell=np.empty((n_mics, self._owner.size), dtype=np.int64),
                row_start=first,
                trains=np.empty((FARROW_DEGREE + 1, n_rirs * self._nfft)),
            )
        return self._work[n_mics]

    def _trains(self, mics: FloatArray) -> FloatArray:
        """Farrow impulse trains (P + 1, n_mics * n_sources, nfft) at receivers (n_mics, 3).

        Row k = mic * n_sources + source holds the train in its first ``length`` samples and
        zeros after (the FFT padding, so no copy is needed before the transform). The array is
        a reused buffer, valid until the next call.
        """
        w = self._buffers(len(mics))
        dist, u, cell = w.dist, w.u, w.cell
        # |img|^2 - 2 mic.img + |mic|^2 as before, in place (same operations, same rounding)
        np.matmul(mics, self._images, out=dist)
        dist *= -2.0
        dist += self._norm2
        dist += np.sum(mics**2, axis=1)[:, None]
        np.sqrt(np.maximum(dist, 1e-12, out=dist), out=dist)
        np.multiply(dist, self.fs / self.c, out=u)
        u += FDL2  # u: delay [samples], then its fractional part - 1/2
        np.floor(u, out=cell, casting="unsafe")
        u -= cell
        u -= 0.5
        cell += w.row_start
        term = np.divide(self._damping, dist).ravel()
        flat_cell, flat_u, n_cells = cell.ravel(), u.ravel(), w.trains.shape[1]
        for p in range(FARROW_DEGREE + 1):
            w.trains[p] = np.bincount(flat_cell, term, minlength=n_cells)
            term *= flat_u
        return w.trains.reshape(FARROW_DEGREE + 1, -1, self._nfft)

    def rirs(self, mics: npt.ArrayLike) -> FloatArray:
        """RIRs (n_mics, n_sources, length) float64 for receivers ``mics`` (n_mics, 3) [m]."""
        mics = np.atleast_2d(np.asarray(mics, dtype=float))
        spectra = sfft.rfft(self._trains(mics), axis=2, workers=1)  # (P+1, n_rirs, F)
        spectra = np.einsum("pkf,pf->kf", spectra, self._coef_spectra)
        h = sfft.irfft(spectra, self._nfft, axis=1, workers=1)[:, FDL2 : FDL2 + self.length]
        h = sps.sosfiltfilt(self._hpf, h, axis=1)
        return h.reshape(len(mics), self.n_sources, self.length)


def crossfade_window(n: int) -> FloatArray:
    """(n,) raised cosine rising from ~0 to ~1 over a block."""
    return 0.5 - 0.5 * np.cos(np.pi * (np.arange(n) + 0.5) / n)


class BlockConvolver:
    """Convolves blocks of dry source signals with time-varying RIRs (overlap-save).

    rirs : (n_mics, n_sources, length) float; blocks are (n_sources, block) -> (block, n_mics).
    Uniformly partitioned overlap-save: the RIRs are cut into ``block``-sample partitions and
    the spectra of the last input frames are kept in a frequency-domain delay line, so each
    block costs one short FFT per source instead of an FFT of the whole history.
    """

    def __init__(self, rirs: FloatArray, block: int) -> None:
        n_mics, n_src, length = rirs.shape
        self.block = block
        self._parts = max(1, -(-length // block))  # partitions covering the RIRs
        # frame >= 2 blocks: its last block of circular output is free of wrap-around
        self._nfft = sfft.next_fast_len(2 * block, real=True)
        self._frame = np.zeros((n_src, self._nfft))  # last nfft input samples
        # frame spectra, stored twice so that [newest : newest + parts] is newest-first
        self._delay_line = np.zeros((n_src, 2 * self._parts, self._nfft // 2 + 1), complex)
        self._newest = 0
        # partitions zero-padded to nfft; the padding is written once, never touched again
        self._padded = np.zeros((n_mics, n_src, self._parts, self._nfft))
        self._spectra = self._transform(rirs)
        self._fade = crossfade_window(block)

    def _transform(self, rirs: FloatArray) -> npt.NDArray[np.complex128]:
        """Partition spectra (n_mics, n_sources, parts, nfft // 2 + 1) of ``rirs``."""
        length, b, k = rirs.shape[2], self.block, self._parts
        if length > k * b:
            raise ValueError("RIRs longer than the convolver was built for")
        full = length // b  # whole partitions; the rest goes into the next one
        self._padded[:, :, :full, :b] = rirs[:, :, : full * b].reshape(*rirs.shape[:2], full, b)
        if full < k:
            self._padded[:, :, full, : length - full * b] = rirs[:, :, full * b :]
            self._padded[:, :, full, length - full * b : b] = 0.0
        self._padded[:, :, full + 1 :, :b] = 0.0  # shorter RIRs than at construction
        return sfft.rfft(self._padded, axis=3, workers=1)

    def _render(self, spectra: npt.NDArray[np.complex128]) -> FloatArray:
        recent = self._delay_line[:, self._newest : self._newest + self._parts]
        y = sfft.irfft(np.einsum("skf,mskf->mf", recent, spectra), self._nfft, axis=1, workers=1)
        return y[:, -self.block :].T

    def process(self, dry: FloatArray, new_rirs: FloatArray | None = None) -> FloatArray:
        """Render one block; with ``new_rirs`` crossfade from the current RIRs to them."""
        self._frame[:, : -self.block] = self._frame[:, self.block :].copy()
        self._frame[:, -self.block :] = dry
        self._newest = (self._newest - 1) % self._parts  # partition k meets k blocks ago
        spectrum = sfft.rfft(self._frame, axis=1, workers=1)
        self._delay_line[:, self._newest] = spectrum
        self._delay_line[:, self._newest + self._parts] = spectrum
        out = self._render(self._spectra)
        if new_rirs is not None:
            new_spectra = self._transform(new_rirs)
            out += self._fade[:, None] * (self._render(new_spectra) - out)
            self._spectra = new_spectra
        return out


class PyroomacousticsRirs:
    """The naive reference: rebuild the room and run ``compute_rir()`` for every update.

    Same interface as ``FastRirs``; RIRs are cut or zero-padded to ``length`` [samples], fixed
    from the start pose with room for the longest path in the room.
    """

    def __init__(
        self,
        room_size: tuple[float, float, float],
        sources: npt.ArrayLike,
        absorption: Absorption,
        max_order: int,
        fs: int,
        speed_of_sound: float,
        ray_tracing: bool = False,
        start_mics: npt.ArrayLike | None = None,
    ) -> None:
        self._args = (list(room_size), np.asarray(sources, dtype=float), absorption, max_order)
        self.fs, self.c, self._ray_tracing = fs, speed_of_sound, ray_tracing
        self.length = 1 << 16
        centre = np.asarray(room_size, dtype=float)[None, :] / 2
        probe = self.rirs(centre if start_mics is None else start_mics)
        used = np.nonzero(np.any(np.abs(probe) > 0, axis=(0, 1)))[0]
        margin = math.ceil(np.linalg.norm(room_size) / self.c * fs)
        self.length = int(used[-1]) + 1 + margin

    def rirs(self, mics: npt.ArrayLike) -> FloatArray:
        import pyroomacoustics as pra

        size, sources, absorption, max_order = self._args
        room = pra.ShoeBox(
            size,
            fs=self.fs,
            materials=pra_materials(absorption),
            max_order=max_order,
            air_absorption=False,
            ray_tracing=self._ray_tracing,
        )  # c: pra constant, 343 m/s
        for src in sources:
            room.add_source(list(src))
        room.add_microphone_array(np.atleast_2d(np.asarray(mics, dtype=float)).T)
        room.compute_rir()
        out = np.zeros((len(room.rir), len(sources), self.length))
        for m, per_mic in enumerate(room.rir):
            for s, h in enumerate(per_mic):
                n = min(self.length, len(h))
                out[m, s, :n] = h[:n]
        return out
