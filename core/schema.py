"""The names and codes every front end writes and reads: one schema for the command line, the
Blender, PyMeshLab and Open3D adapters and the figures.

Per-vertex results
    Scalars, one value per input vertex, stored as ``double`` properties in PLY files, as
    custom scalar attributes in PyMeshLab, as ``(n, 1)`` tensor attributes in Open3D and as
    POINT-domain attributes in Blender: :data:`GRADIENT_X`, :data:`GRADIENT_Y`,
    :data:`GRADIENT_Z`, :data:`MAGNITUDE`, :data:`CRITICAL`, :data:`JACOBI`, :data:`KAPPA`
    (and :data:`NOISE` for a per-point noise scale). Hosts that hold 3-vectors per vertex
    also keep the gradient as one vector attribute, :data:`GRADIENT`; in files it is always
    the three scalars, which every reader understands.

Kinds of critical points
    :class:`Kind`, an integer code per vertex (the value of :data:`CRITICAL`), with one
    marker colour per kind in :data:`KIND_COLOURS`.

PLY layout
    One ``vertex`` element: ``x``, ``y``, ``z`` (double), then the result properties (double)
    in the order of :data:`RESULT_PROPERTIES`, then ``quality`` (double, a copy of the
    command's main result, :data:`MAIN_RESULT`, the one scalar MeshLab shows); for a mesh, one
    ``face`` element with the list property ``vertex_indices`` (uchar count, int indices).
    Binary little-endian, so every double reads back exactly.

Examples
--------
>>> from eigengrad import schema
>>> schema.GRADIENT_PROPERTIES
('eigengrad_gradient_x', 'eigengrad_gradient_y', 'eigengrad_gradient_z')
>>> schema.Kind(2).label
'saddle'
>>> schema.KIND_COLOURS[schema.Kind.MAXIMUM]
(0.839, 0.153, 0.157)
"""

from __future__ import annotations

import enum

__all__ = [
    "GRADIENT",
    "GRADIENT_X",
    "GRADIENT_Y",
    "GRADIENT_Z",
    "GRADIENT_PROPERTIES",
    "MAGNITUDE",
    "CRITICAL",
    "JACOBI",
    "KAPPA",
    "NOISE",
    "RESULT_PROPERTIES",
    "QUALITY",
    "MAIN_RESULT",
    "Kind",
    "CRITICAL_KINDS",
    "KIND_COLOURS",
    "KIND_HEX",
    "JACOBI_COLOUR",
    "PLY_VERTEX",
    "PLY_FACE",
    "PLY_FACE_INDICES",
    "PLY_POSITIONS",
]

#: The gradient as one per-vertex 3-vector, where the host stores vectors (PyMeshLab point
#: attribute, Open3D ``(n, 3)`` tensor attribute, Blender FLOAT_VECTOR attribute).
GRADIENT = "eigengrad_gradient"
#: The gradient's components, one scalar each (PLY properties and every host).
GRADIENT_X = "eigengrad_gradient_x"
GRADIENT_Y = "eigengrad_gradient_y"
GRADIENT_Z = "eigengrad_gradient_z"
GRADIENT_PROPERTIES = (GRADIENT_X, GRADIENT_Y, GRADIENT_Z)
#: The gradient's length, in units of the function per unit of the coordinates.
MAGNITUDE = "eigengrad_magnitude"
#: The kind of critical point at each vertex, a :class:`Kind` code (0 at regular vertices).
CRITICAL = "eigengrad_critical"
#: 1 at the vertices of the Jacobi set, else 0.
JACOBI = "eigengrad_jacobi"
#: ``kappa = <grad f x grad g, n>``, whose sign change marks the Jacobi set.
KAPPA = "eigengrad_kappa"
#: A per-point noise scale (same units as the coordinates); an input, not a result.
NOISE = "eigengrad_noise"
#: Every per-vertex result property, in the order they are written to a PLY file.
RESULT_PROPERTIES = (*GRADIENT_PROPERTIES, MAGNITUDE, CRITICAL, JACOBI, KAPPA)
#: The PLY vertex property MeshLab shows as the per-vertex scalar.
QUALITY = "quality"
#: The result each command also writes as :data:`QUALITY`.
MAIN_RESULT = {"gradient": MAGNITUDE, "critical": CRITICAL, "jacobi": JACOBI}


class Kind(enum.IntEnum):
    """The kind of a vertex for a function: the code stored in :data:`CRITICAL`.

    Examples
    --------
    >>> Kind.SADDLE == 2
    True
    >>> [kind.label for kind in CRITICAL_KINDS]
    ['minimum', 'saddle', 'maximum']
    """

    REGULAR = 0
    MINIMUM = 1
    SADDLE = 2
    MAXIMUM = 3

    @property
    def label(self) -> str:
        """The kind's name in results and messages: ``"minimum"``, ``"saddle"``, ... (the
        regular kind is ``"none"``, as in :attr:`eigengrad.CriticalPoints.kinds`).

        Examples
        --------
        >>> Kind.MINIMUM.label, Kind.REGULAR.label
        ('minimum', 'none')
        """
        return "none" if self is Kind.REGULAR else self.name.lower()

    @property
    def plural(self) -> str:
        """The plural used in summaries: ``"minima"``, ``"saddles"``, ``"maxima"``.

        Examples
        --------
        >>> [kind.plural for kind in CRITICAL_KINDS]
        ['minima', 'saddles', 'maxima']
        """
        return {Kind.REGULAR: "regular points", Kind.MINIMUM: "minima", Kind.SADDLE: "saddles",
                Kind.MAXIMUM: "maxima"}[self]

    @classmethod
    def from_label(cls, label: str) -> Kind:
        """The kind named ``label`` (``"minimum"``, ``"saddle"``, ``"maximum"``, ``"none"``).

        Parameters
        ----------
        label : str
            A kind's name, in any case.

        Returns
        -------
        Kind
            The kind of that name.

        Raises
        ------
        ValueError
            When no kind has that name.

        Examples
        --------
        >>> Kind.from_label("Saddle") is Kind.SADDLE
        True
        >>> Kind.from_label("peak")
        Traceback (most recent call last):
            ...
        ValueError: unknown kind 'peak'; expected one of ['none', 'minimum', 'saddle', 'maximum']
        """
        for kind in cls:
            if kind.label == str(label).lower():
                return kind
        raise ValueError(f"unknown kind {label!r}; expected one of {[k.label for k in cls]}")


#: The kinds that are critical, in the order summaries list them.
CRITICAL_KINDS = (Kind.MINIMUM, Kind.SADDLE, Kind.MAXIMUM)
#: Marker colour of each critical kind, as a hex string (matplotlib's tab:blue, tab:green,
#: tab:red) ...
KIND_HEX = {Kind.MINIMUM: "#1f77b4", Kind.SADDLE: "#2ca02c", Kind.MAXIMUM: "#d62728"}
#: ... and as RGB in [0, 1], rounded to three decimals.
KIND_COLOURS = {kind: tuple(round(int(code[i:i + 2], 16) / 255.0, 3) for i in (1, 3, 5))
                for kind, code in KIND_HEX.items()}
#: RGB of the Jacobi set's points and curves.
JACOBI_COLOUR = (0.85, 0.1, 0.75)

#: PLY element and property names of the layout above.
PLY_VERTEX = "vertex"
PLY_FACE = "face"
PLY_FACE_INDICES = "vertex_indices"
PLY_POSITIONS = ("x", "y", "z")
