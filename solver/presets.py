"""Named lighting presets (a directional light plus ambient) and exposure matching.

Directions are in camera space, as everywhere in :mod:`solver`: x to the right *of the picture*, y up,
z toward the viewer, pointing from the face toward the light. **"left" means the left of the picture as
the viewer sees it, camera -x** (which is the subject's own right side); "right" is camera +x. A preset
is written as an azimuth ``A`` (degrees, positive toward the picture's right) and an elevation ``E``
(degrees, positive up), ``direction = (cos E sin A, sin E, cos E cos A)``; ``A = E = 0`` is the camera
axis.

:func:`preset_lighting` gives a preset's SH coefficients (9, 1) in the paper's h1 ... h9 convention
(:func:`solver.sh.lighting_from_direction`): a white light of irradiance ``intensity * max(n . w, 0) +
ambient``. Their absolute scale is arbitrary; :func:`match_exposure` rescales any target lighting so
that the face keeps the photo's exposure (the ``relight`` command line applies presets through it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from .errors import RelightError

if TYPE_CHECKING:       # numpy loads with the first preset_lighting: `relight presets` lists them without it
    import numpy as np

__all__ = ["Preset", "PRESETS", "UnknownPresetError", "direction_from_angles", "preset_lighting",
           "match_exposure"]


class UnknownPresetError(RelightError):
    """A lighting preset name that is not in :data:`PRESETS`."""


def direction_from_angles(azimuth_deg: float, elevation_deg: float) -> tuple[float, float, float]:
    """Unit camera-space direction toward a light at azimuth ``A`` and elevation ``E``.

    Parameters
    ----------
    azimuth_deg : float
        ``A`` in degrees, positive toward the picture's right (camera +x); 0 is the camera axis.
    elevation_deg : float
        ``E`` in degrees, positive up.

    Returns
    -------
    tuple of float, length 3
        ``(cos E sin A, sin E, cos E cos A)``, rounded to 12 decimals.
    """
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    v = (math.cos(e) * math.sin(a), math.sin(e), math.cos(e) * math.cos(a))
    return tuple(float(round(c, 12)) + 0.0 for c in v)


@dataclass(frozen=True)
class Preset:
    """A directional light of ``intensity`` toward ``direction`` (unit, camera space) plus ``ambient``.

    Attributes
    ----------
    name : str
        The name ``relight --light`` takes.
    azimuth, elevation : float
        Degrees, as :func:`direction_from_angles` takes them.
    intensity : float
        Irradiance of the light on a surface facing it.
    ambient : float
        Uniform irradiance added.
    description : str
        One line for ``relight presets``.
    """

    name: str
    azimuth: float
    elevation: float
    intensity: float
    ambient: float
    description: str

    @property
    def direction(self) -> tuple[float, float, float]:
        """Unit camera-space direction toward the light (:func:`direction_from_angles`)."""
        return direction_from_angles(self.azimuth, self.elevation)


def _p(name, az, el, ambient, description, intensity=1.0) -> tuple[str, Preset]:
    return name, Preset(name, float(az), float(el), float(intensity), float(ambient), description)


#: The presets by name. "left"/"right" are the picture's left/right (camera -x/+x), see the module text.
PRESETS: dict[str, Preset] = dict([
    _p("front", 0, 0, 0.20, "flat light from the camera: few shadows"),
    _p("left", -60, 0, 0.15, "side light from the picture's left, 60 deg off the camera axis"),
    _p("right", 60, 0, 0.15, "side light from the picture's right, 60 deg off the camera axis"),
    _p("top", 0, 65, 0.15, "overhead light, 65 deg above the camera axis: shadowed eyes"),
    _p("bottom", 0, -55, 0.15, "light from below, 55 deg under the camera axis (under-lighting)"),
    _p("rembrandt-left", -45, 40, 0.10, "Rembrandt: key light 45 deg to the picture's left and 40 deg up; "
       "the far cheek in shadow but for a small triangle of light"),
    _p("rembrandt-right", 45, 40, 0.10, "Rembrandt: key light 45 deg to the picture's right and 40 deg up; "
       "the far cheek in shadow but for a small triangle of light"),
    _p("split-left", -90, 0, 0.05, "split: light at 90 deg from the picture's left; the face lit half and half"),
    _p("split-right", 90, 0, 0.05, "split: light at 90 deg from the picture's right; the face lit half and half"),
    _p("butterfly", 0, 45, 0.15, "butterfly (Paramount): high in front, 45 deg up; a small shadow under the nose"),
    _p("loop-left", -30, 25, 0.15, "loop: 30 deg to the picture's left, 25 deg up; the nose shadow loops "
       "toward the far cheek"),
    _p("loop-right", 30, 25, 0.15, "loop: 30 deg to the picture's right, 25 deg up; the nose shadow loops "
       "toward the far cheek"),
])


def get_preset(name: str) -> Preset:
    """The preset called ``name``.

    Parameters
    ----------
    name : str
        A key of :data:`PRESETS`.

    Returns
    -------
    Preset

    Raises
    ------
    UnknownPresetError
        If there is no such preset; the message names the known ones.
    """
    try:
        return PRESETS[name]
    except (KeyError, TypeError):
        raise UnknownPresetError(f"unknown lighting preset {name!r}; known presets: "
                                 f"{', '.join(PRESETS)}") from None


def preset_lighting(name: str) -> np.ndarray:
    """SH lighting coefficients of the preset ``name`` (white light, the paper's convention).

    Parameters
    ----------
    name : str
        A key of :data:`PRESETS`.

    Returns
    -------
    numpy.ndarray, shape (9, 1)
        :func:`solver.sh.lighting_from_direction` of the preset's direction, intensity and ambient.

    Raises
    ------
    UnknownPresetError
        If there is no such preset.
    """
    from .sh import lighting_from_direction

    p = get_preset(name)
    return lighting_from_direction(p.direction, color=(1.0,), intensity=p.intensity, ambient=p.ambient)


def match_exposure(decomposition, lighting) -> np.ndarray:
    """``lighting`` scaled so that the face's mean shading under it equals the photo's.

    The means are taken over the face pixels weighted by the feathered mask, of
    ``decomposition.shading(lighting)`` and of ``decomposition.shading()`` (the fitted lighting, which
    reproduces the photo), over all colour channels together: one scale factor, so a coloured target
    keeps its colour.

    Parameters
    ----------
    decomposition : solver.decompose.Decomposition
        The photo's decomposition (its ``mask``, ``face_index`` and ``shading``).
    lighting : array_like, shape (9,), (9, 1) or (9, C)
        The target lighting.

    Returns
    -------
    numpy.ndarray
        ``lighting`` times one scale factor, in its shape.

    Raises
    ------
    RelightError
        When the target leaves the face (almost) unlit, e.g. a light from behind the head with no
        ambient.
    """
    import numpy as np

    d = decomposition
    L = np.asarray(lighting, dtype=np.float64)
    w = np.asarray(d.mask, dtype=np.float64).ravel()[d.face_index]
    if not w.sum() > 0:
        w = np.ones_like(w)
    w = w / w.sum()
    source = float(w @ np.asarray(d.shading(), dtype=np.float64).mean(axis=1))
    target = float(w @ np.asarray(d.shading(L), dtype=np.float64).mean(axis=1))
    if not np.isfinite(target) or target <= 1e-6 * max(abs(source), 1e-12):
        raise RelightError("cannot match the photo's exposure: the target lighting leaves the face unlit")
    return L * (source / target)
