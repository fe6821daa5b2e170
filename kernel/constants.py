"""Physical constants (SI, CODATA 2018) and the model's vocabularies.

One owner for every fixed name the kernel and the pipeline share: the pipeline imports these
instead of keeping copies (campaign validation, store flags, figures).

Constants
---------
EPS0 : float
    Vacuum permittivity [F/m].
KB : float
    Boltzmann constant [J/K].
E_CHARGE : float
    Elementary charge [C].

Structures
----------
LATTICES : tuple of str
    Particle arrangements ``sc``, ``bcc``, ``fcc``, ``random``.
GAMMA : dict
    Particles per conventional cubic cell of each lattice.
CLOSE_PACKING : dict
    Close-packing volume fraction of each undistorted lattice [1].
RANDOM_ETA_MAX : float
    Largest volume fraction accepted for random insertion [1].
MAX_POLYDISPERSITY : float
    Largest relative standard deviation of the particle radius [1].

Springs
-------
SPRING_LAWS, DEFAULT_SPRING_LAW : tuple of str, str
    Bond force laws (``kernel.spring_laws``) and the paper's (``hookean``).
DEFAULT_MAX_EXTENSION : float
    Contour length over rest length of fene/langevin bonds [1].

Solvers and outcomes
--------------------
RELAXATIONS, DEFAULT_RELAXATION : tuple of str, str
    Which box lengths a strain solve relaxes at constant volume.
STRAIN_METHODS, DEFAULT_STRAIN_METHOD : tuple of str, str
    How a strain is found (quasi-static, MD, linear response).
BOUNDARIES, DEFAULT_BOUNDARY : tuple of str, str
    Boundary conventions of the dipole sum, and the default (``tinfoil``).
SOLVER_STATUSES, TASK_STATUSES, EQUILIBRIUM_STATUSES : tuple of str
    Outcomes of a strain solve, of a task, and those that carry an equilibrium strain.

Each constant's own docstring below gives its meaning, source and the measurement behind it.
"""
import math

EPS0 = 8.8541878128e-12
"""Vacuum permittivity [F/m]."""

KB = 1.380649e-23
"""Boltzmann constant [J/K]."""

E_CHARGE = 1.602176634e-19
"""Elementary charge [C] (the paper's energy unit e^2 / (4 pi eps0 eps_m sigma) in Fig. 9)."""

LATTICES = ("sc", "bcc", "fcc", "random")
"""Particle arrangements (paper Section 3)."""

GAMMA = {"sc": 1, "bcc": 2, "fcc": 4}
"""Particles per conventional cubic cell; lattice constant r_p = (gamma V_p / eta)^(1/3)."""

CLOSE_PACKING = {"sc": math.pi / 6.0, "bcc": math.sqrt(3.0) * math.pi / 8.0,
                 "fcc": math.pi / (3.0 * math.sqrt(2.0))}
"""Close packing of the undistorted lattices (touching nearest neighbours) [1]."""

RANDOM_ETA_MAX = 0.30
"""Largest random volume fraction accepted [1]: random sequential addition of hard spheres jams
near eta = 0.38 (Widom; Talbot et al.) and insertion slows down sharply well before that."""

SPRING_LAWS = ("hookean", "fene", "langevin")
"""Bond force laws (``kernel.spring_laws``)."""

DEFAULT_SPRING_LAW = "hookean"
"""The paper's Gaussian chains (Section 2.4)."""

DEFAULT_MAX_EXTENSION = 4.0
"""Contour length over rest length of fene/langevin bonds, L_c / r0 = sqrt(n) with n = 16 Kuhn
segments [1] (derivation in ``kernel.spring_laws``)."""

MAX_POLYDISPERSITY = 0.5
"""Largest relative standard deviation of the particle radius (``kernel.lattice``, log-normal):
at 0.5 the largest of 1000 radii is about 3.2 sigma/2 and the smallest about 0.16 sigma/2."""

RELAXATIONS = ("tetragonal", "orthorhombic")
"""Which box lengths a strain solve relaxes at constant volume: L_x = L_y (the paper's), or all
three (``kernel.solvers.orthorhombic``; quasi-static only)."""

DEFAULT_RELAXATION = "tetragonal"
"""The paper's box: L_x = L_y."""

STRAIN_METHODS = ("quasistatic", "md", "linear")
"""How a strain is found: the temperature-zero balance (``kernel.solvers.quasistatic``), the
paper's Appendix B protocol (``kernel.solvers.md``), or the exact small-field limit
(``kernel.linear``)."""

DEFAULT_STRAIN_METHOD = "quasistatic"
"""The fast path: thermal energies are far below the elastic ones (docs/physics.md)."""

BOUNDARIES = ("tinfoil", "vacuum-box", "vacuum-box-center", "vacuum-sphere", "slab")
"""Boundary conventions of the conditionally convergent dipole sum (docs/physics.md)."""

DEFAULT_BOUNDARY = "tinfoil"
"""Conducting surroundings: the bulk limit, and the film between electrodes at fixed voltage."""

SOLVER_STATUSES = ("converged", "contact", "not-converged", "clamped", "unstable", "failed")
"""Outcomes of a strain solve: ``converged`` and ``contact`` (an equilibrium with pairs held
at the core) carry an equilibrium strain; the others store NaN and say why."""

TASK_STATUSES = SOLVER_STATUSES + ("skipped",)
"""Outcomes of a task: a solver status, or ``skipped`` (nothing to compute)."""

EQUILIBRIUM_STATUSES = ("converged", "contact")
"""Statuses whose strain is an equilibrium strain."""
