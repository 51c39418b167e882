"""The scans built into vomkit: what ``vomkit render`` shows with no file given.

>>> import vomkit.data
>>> vomkit.data.names()
('cta-aorta', 'phantom')

- ``cta-aorta`` (the default): a contrast CT angiography of the chest with a stent-grafted
  aorta, 120 x 126 x 164 voxels of 1.5 mm, int16 HU, with seven structures (the aorta and its
  branches, the T12 vertebra). From TotalSegmentator's test data (Wasserthal et al.,
  *TotalSegmentator: robust segmentation of 104 anatomic structures in CT images*, Radiology:
  AI, 2023), Apache-2.0; the label map joins its masks (``tools/make_sample_cta_aorta.py``).
- ``phantom``: vomkit's procedural CT head phantom in HU, with labels (skin, skull, brain,
  ventricles, vessels), built in code: the volume of the tests.

A scene's ``volume`` names a built-in scan as ``vomkit:NAME``, so that a saved scene renders
the same scan again.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path

from ..camera import Camera
from ..errors import ParameterError
from ..params import HaloParams
from ..scene import Scene
from ..volume import Volume

#: How a scene's ``volume`` names a built-in scan: ``vomkit:cta-aorta``.
PREFIX = "vomkit:"


@dataclass(frozen=True)
class Sample:
    """One built-in scan.

    Attributes:
        name: its name (``--sample NAME``).
        description: one line.
        attribution: the source, to keep with every picture of it.
        license: the license of the data.
    """

    name: str
    description: str
    attribution: str
    license: str

    @property
    def reference(self) -> str:
        """How a scene names it: ``vomkit:NAME``."""
        return PREFIX + self.name


SAMPLES: dict[str, Sample] = {
    s.name: s
    for s in (
        Sample(
            "cta-aorta",
            "CT angiography of the chest, aorta with stent graft, 7 labelled structures",
            "TotalSegmentator test data (Wasserthal et al., Radiology: AI 2023)",
            "Apache-2.0",
        ),
        Sample(
            "phantom",
            "procedural CT head phantom in HU with labels (skin, skull, brain, vessels)",
            "vomkit",
            "MIT",
        ),
    )
}
#: The scan of ``vomkit render`` with no file.
DEFAULT = "cta-aorta"


def names() -> tuple[str, ...]:
    """The names of the built-in scans."""
    return tuple(SAMPLES)


def get(name: str) -> Sample:
    """The built-in scan ``name`` (a :class:`ParameterError` lists them)."""
    try:
        return SAMPLES[name]
    except (KeyError, TypeError):
        raise ParameterError(
            f"unknown sample {name!r}; the built-in scans are {', '.join(names())}"
        ) from None


def sample_name(reference: str | None) -> str | None:
    """``"cta-aorta"`` for ``"vomkit:cta-aorta"``; None for a file path or None."""
    if reference is None or not str(reference).startswith(PREFIX):
        return None
    return get(str(reference)[len(PREFIX) :]).name


def _folder(name: str) -> Path:
    return Path(str(resources.files(__name__).joinpath(name)))


def load(name: str = DEFAULT) -> Volume:
    """The built-in scan ``name`` as a :class:`Volume` (with its labels)."""
    sample = get(name)
    if sample.name == "phantom":
        from ..phantom import cached_phantom

        return cached_phantom()
    from .. import io

    folder = _folder(sample.name)
    volume = io.load(folder / "ct.nii.gz", labels=folder / "labels.seg.nrrd")
    return replace(volume, source=sample.reference)


def scene(name: str = DEFAULT) -> Scene:
    """The scene a built-in scan is shown with when nothing else is asked for."""
    sample = get(name)
    if sample.name == "cta-aorta":
        # The aorta picked out by a red halo, seen from the left anterior oblique at 60 degrees
        # (angiography's standard view of the aortic arch: the arch opens up, the heart moves
        # off the descending aorta).
        return Scene(
            volume=sample.reference,
            transfer_function="ct-vessels",
            camera=Camera(azimuth=60.0),
            halo=HaloParams(structures=(1,), color=(0.85, 0.1, 0.1), size_px=10),
        )
    return Scene(volume=sample.reference)


__all__ = ["DEFAULT", "PREFIX", "SAMPLES", "Sample", "get", "load", "names", "sample_name", "scene"]
