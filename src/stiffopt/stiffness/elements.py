"""Compliant elements beyond the joints (thesis 7.8): a 6x6 compliance at a stated point and frame,
and the beam model of a link (hollow circular or rectangular section; Euler-Bernoulli bending,
torsion, axial, optional Timoshenko shear).

The schemas here are the YAML parameters of :class:`stiffopt.stiffness.ExtendedVJM`::

    tool: {diagonal: [2e-7, 2e-7, 5e-8, 1e-6, 1e-6, 1e-7]}          # at the TCP, TCP axes
    base: {matrix: [[...6 x 6...]], xyz: [0, 0, -0.1], rpy: [0, 0, 0]}  # in the base frame
    links:
      iiwa_link_3: {beam: {section: {type: circle, outer_diameter: 0.12, inner_diameter: 0.10},
                           E: 70e9, G: 26e9, shear: true}}

Beam formulas (a cantilever of length ``L`` clamped at the proximal end, loaded at the distal end;
beam axes: x along the beam, y and z the principal axes of the section), compliance at the distal
end in beam axes, linear first (``[dx dy dz rx ry rz]`` from ``[Fx Fy Fz Mx My Mz]``)::

    C[0,0] = L/(E A)                                   axial
    C[1,1] = L^3/(3 E Iz) + L/(k_y G A)                bending in y (+ Timoshenko shear)
    C[2,2] = L^3/(3 E Iy) + L/(k_z G A)                bending in z (+ Timoshenko shear)
    C[3,3] = L/(G Jt)                                  torsion
    C[4,4] = L/(E Iy),  C[5,5] = L/(E Iz)              end rotation under an end moment
    C[1,5] = C[5,1] = +L^2/(2 E Iz)                    force y -> rotation z (and moment z -> y)
    C[2,4] = C[4,2] = -L^2/(2 E Iy)                    force z -> rotation -y

Units: m/N, 1/N, rad/(N m); E and G in Pa; lengths in m.
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from ..errors import InputError, ShapeError
from ..geometry import rotation_from_rpy
from ..screw import frame_change

__all__ = ["ComplianceSpec", "LinkSpec", "BeamSpec", "CircleSection", "RectangleSection",
           "SectionProperties", "beam_compliance", "check_compliance_matrix", "axes_change"]

Vec3 = tuple[float, float, float]
Vec6 = tuple[float, float, float, float, float, float]
PosFloat = Annotated[float, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0)]


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def check_compliance_matrix(M, name: str = "compliance") -> np.ndarray:
    """A compliance (6, 6): finite, symmetric (1e-9 of its largest entry), positive semi-definite."""
    try:
        C = np.array(M, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a 6x6 array of numbers, got {M!r}") from None
    if C.shape != (6, 6):
        raise ShapeError(f"{name} must have shape (6, 6) (rows/cols x y z rx ry rz), got {C.shape}")
    if not np.all(np.isfinite(C)):
        raise InputError(f"{name} contains NaN or inf")
    scale = max(float(np.max(np.abs(C))), 1e-300)
    if float(np.max(np.abs(C - C.T))) > 1e-9 * scale:
        i, j = np.unravel_index(np.argmax(np.abs(C - C.T)), C.shape)
        raise InputError(f"{name} must be symmetric: entry [{i},{j}] = {C[i, j]:.6g} differs from "
                         f"[{j},{i}] = {C[j, i]:.6g}")
    C = 0.5 * (C + C.T)
    w = np.linalg.eigvalsh(C / scale) * scale
    if float(w[0]) < -1e-9 * max(float(np.max(np.abs(w))), 1e-300):
        raise InputError(f"{name} must be positive semi-definite (a compliance); smallest eigenvalue "
                         f"{float(w[0]):.3g}")
    return C


def axes_change(C: np.ndarray, R_new_old: np.ndarray) -> np.ndarray:
    """A compliance at one point re-expressed in other axes: ``H C H^T``, ``H = diag(R, R)`` (A.17)."""
    H = frame_change(R_new_old)
    return H @ C @ H.T


class ComplianceSpec(_Spec):
    """A 6x6 compliance given directly: ``matrix`` (6 x 6) or ``diagonal`` (6), at point ``xyz``
    (m) of its element's frame, in the axes rotated by URDF ``rpy`` (rad) from that frame.

    The element's frame is: the base frame (``base``), the TCP frame (``tool``), the URDF link
    frame (``links``). Units m/N, 1/N, rad/(N m)."""

    matrix: tuple[Vec6, Vec6, Vec6, Vec6, Vec6, Vec6] | None = None
    diagonal: tuple[NonNegFloat, NonNegFloat, NonNegFloat, NonNegFloat, NonNegFloat, NonNegFloat] | None = None
    xyz: Vec3 = (0.0, 0.0, 0.0)
    rpy: Vec3 = (0.0, 0.0, 0.0)

    @model_validator(mode="after")
    def _one_form(self):
        if (self.matrix is None) == (self.diagonal is None) and not self._is_link_beam():
            raise ValueError("give exactly one of matrix (6 x 6) or diagonal (6 values)")
        if self.matrix is not None:
            check_compliance_matrix(self.matrix, "matrix")  # InputError is a ValueError
        return self

    def _is_link_beam(self) -> bool:
        return False

    def local_matrix(self) -> np.ndarray:
        """The 6x6 compliance in its own axes (``rpy``), at ``xyz``."""
        if self.matrix is not None:
            return check_compliance_matrix(self.matrix, "matrix")
        return np.diag(np.asarray(self.diagonal, dtype=float))

    def in_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """``(point (3,), C (6, 6))``: the point and the compliance there, in the element frame's axes."""
        R = rotation_from_rpy(np.asarray(self.rpy, dtype=float))
        return np.asarray(self.xyz, dtype=float), axes_change(self.local_matrix(), R)


class CircleSection(_Spec):
    """Hollow (or solid: ``inner_diameter: 0``) circular tube, m."""

    type: Literal["circle"]
    outer_diameter: PosFloat
    inner_diameter: NonNegFloat = 0.0

    @model_validator(mode="after")
    def _inner(self):
        if self.inner_diameter >= self.outer_diameter:
            raise ValueError(f"inner_diameter {self.inner_diameter:g} m must be smaller than "
                             f"outer_diameter {self.outer_diameter:g} m")
        return self


class RectangleSection(_Spec):
    """Rectangular box section ``width`` (along beam y) x ``height`` (along beam z), m; ``wall``
    thickness for a hollow box (default: solid)."""

    type: Literal["rectangle"]
    width: PosFloat
    height: PosFloat
    wall: PosFloat | None = None

    @model_validator(mode="after")
    def _wall(self):
        if self.wall is not None and 2 * self.wall >= min(self.width, self.height):
            raise ValueError(f"wall {self.wall:g} m must be less than half of width and height "
                             f"({self.width:g} m, {self.height:g} m)")
        return self


class SectionProperties(BaseModel):
    """Area ``A`` (m^2), second moments ``Iy``, ``Iz`` (m^4, bending in z and y), torsion
    constant ``Jt`` (m^4), shear coefficients ``ky``, ``kz`` (shear area ``k A``)."""

    model_config = ConfigDict(frozen=True)
    A: float
    Iy: float
    Iz: float
    Jt: float
    ky: float
    kz: float


def _circle(s: CircleSection, nu: float) -> SectionProperties:
    R, r = 0.5 * s.outer_diameter, 0.5 * s.inner_diameter
    A = np.pi * (R**2 - r**2)
    I = np.pi * (R**4 - r**4) / 4
    m = r / R
    # Cowper (1966), hollow circle: k = 6 (1 + nu)(1 + m^2)^2 / ((7 + 6 nu)(1 + m^2)^2 + (20 + 12 nu) m^2)
    k = 6 * (1 + nu) * (1 + m**2) ** 2 / ((7 + 6 * nu) * (1 + m**2) ** 2 + (20 + 12 * nu) * m**2)
    return SectionProperties(A=A, Iy=I, Iz=I, Jt=2 * I, ky=k, kz=k)


def _rectangle(s: RectangleSection, nu: float) -> SectionProperties:
    b, h = s.width, s.height
    if s.wall is None:
        A = b * h
        Iy, Iz = b * h**3 / 12, h * b**3 / 12
        a_, c_ = max(b, h), min(b, h)
        # Roark, solid rectangle: Jt = a c^3 (1/3 - 0.21 (c/a)(1 - c^4 / (12 a^4)))
        Jt = a_ * c_**3 * (1 / 3 - 0.21 * (c_ / a_) * (1 - c_**4 / (12 * a_**4)))
        k = 10 * (1 + nu) / (12 + 11 * nu)  # Cowper, solid rectangle
        return SectionProperties(A=A, Iy=Iy, Iz=Iz, Jt=Jt, ky=k, kz=k)
    t = s.wall
    bi, hi = b - 2 * t, h - 2 * t
    A = b * h - bi * hi
    Iy, Iz = (b * h**3 - bi * hi**3) / 12, (h * b**3 - hi * bi**3) / 12
    # Bredt, thin-walled closed section: Jt = 4 A_m^2 t / perimeter of the mid-line
    Jt = 2 * t * (b - t) ** 2 * (h - t) ** 2 / (b + h - 2 * t)
    # shear is carried by the walls parallel to the load: shear area 2 t h (load along z), 2 t b (y)
    return SectionProperties(A=A, Iy=Iy, Iz=Iz, Jt=Jt, ky=2 * t * b / A, kz=2 * t * h / A)


class BeamSpec(_Spec):
    """A link as a straight prismatic beam between its joint origins (length from the kinematics).

    ``E``, ``G``: Young's and shear modulus, Pa. ``shear``: add Timoshenko shear deflection."""

    section: Annotated[CircleSection | RectangleSection, Field(discriminator="type")]
    E: PosFloat
    G: PosFloat
    shear: bool = False

    @property
    def poisson(self) -> float:
        """``nu = E / (2 G) - 1`` (isotropic material)."""
        return self.E / (2 * self.G) - 1

    def properties(self) -> SectionProperties:
        nu = self.poisson
        return _circle(self.section, nu) if self.section.type == "circle" else _rectangle(self.section, nu)

    def compliance(self, length: float) -> np.ndarray:
        """Compliance (6, 6) of the cantilever of ``length`` m at its free end, beam axes."""
        return beam_compliance(length, self.E, self.G, self.properties(), self.shear)


def beam_compliance(L: float, E: float, G: float, s: SectionProperties, shear: bool = False) -> np.ndarray:
    """Cantilever compliance (6, 6) at the free end in beam axes (x along the beam), see the module
    docstring; ``shear`` adds ``L / (k G A)`` to the lateral entries (Timoshenko)."""
    C = np.zeros((6, 6))
    C[0, 0] = L / (E * s.A)
    C[1, 1] = L**3 / (3 * E * s.Iz)
    C[2, 2] = L**3 / (3 * E * s.Iy)
    if shear:
        C[1, 1] += L / (s.ky * G * s.A)
        C[2, 2] += L / (s.kz * G * s.A)
    C[3, 3] = L / (G * s.Jt)
    C[4, 4] = L / (E * s.Iy)
    C[5, 5] = L / (E * s.Iz)
    C[1, 5] = C[5, 1] = L**2 / (2 * E * s.Iz)
    C[2, 4] = C[4, 2] = -(L**2) / (2 * E * s.Iy)
    return C


class LinkSpec(ComplianceSpec):
    """A link's compliance: ``beam`` (the beam model), or ``matrix``/``diagonal`` at ``xyz`` and
    ``rpy`` in the URDF link frame (the child link of the joint that moves it)."""

    beam: BeamSpec | None = None

    def _is_link_beam(self) -> bool:
        return self.beam is not None

    @model_validator(mode="after")
    def _beam_alone(self):
        if self.beam is not None and (self.matrix is not None or self.diagonal is not None
                                      or any(self.xyz) or any(self.rpy)):
            raise ValueError("give either beam or matrix/diagonal (with xyz, rpy), not both")
        return self
