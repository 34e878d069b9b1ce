# Hand-written stub of the Rust extension; `python -m mypy.stubtest kmpgym._spdkmp` keeps it honest.
from collections.abc import Sequence
from os import PathLike
from typing import Any, Literal, TypedDict, Unpack, final, overload

import numpy as np
import numpy.typing as npt

__all__ = [
    "LEARN_DEFAULTS",
    "MUJOCO_HEADER_VERSION",
    "SKILL_FORMAT_VERSION",
    "ControllerGains",
    "ExecutionState",
    "Gmm",
    "Kmp",
    "NativeEpisode",
    "PressRule",
    "SpdSkill",
    "TrajectorySkill",
    "__version__",
    "bounded_exp_map",
    "check_spd",
    "chol_unvec",
    "chol_vec",
    "distance",
    "exp_map",
    "expm",
    "gmr",
    "is_spd",
    "karcher_mean",
    "log_map",
    "logm",
    "mandel",
    "nearest_spd",
    "numerics_info",
    "run_native_batch",
    "saturate_eigenvalues",
    "solve_ik_native",
    "sqrtm",
    "unmandel",
]

__version__: str
SKILL_FORMAT_VERSION: int
MUJOCO_HEADER_VERSION: int
"""``mjVERSION_HEADER`` of the MuJoCo headers the native runner's bindings came from."""

_F64 = npt.NDArray[np.float64]
_Array = npt.ArrayLike
_Metric = Literal["log_euclidean", "affine_invariant", "jbld", "jbld_squared"]
_Mapping = Literal["cholesky", "riemannian"]
_Init = Literal["equal_bins", "kmeans++"]
_InsertMode = Literal["append", "replace_nearest"]

class _LearnOptions(TypedDict, total=False):
    """Keyword options of ``learn``; their defaults are the core's, in ``LEARN_DEFAULTS``."""

    n_components: int
    sigma_f2: float | None
    r: float | None
    lam: float
    lambda_c: float | None
    insert_mode: _InsertMode | str
    reg_covar: float
    init: _Init | str
    seed: int
    max_iter: int
    tol: float
    center_outputs: bool
    output_noise: float
    reference_inputs: _Array | None

class _SpdLearnOptions(_LearnOptions, total=False):
    mapping: _Mapping | str

LEARN_DEFAULTS: dict[str, Any]
"""The defaults of ``SpdSkill.learn``/``TrajectorySkill.learn`` options (from the Rust core)."""

def chol_vec(x: _Array) -> _F64:
    """Cholesky vector (eq. 1) of [m, m] or [N, m, m] SPD matrices: the upper triangle of A
    (X = AᵀA) row by row, [n] or [N, n]. NotSpdError, NotSymmetricError, ShapeError."""

def chol_unvec(v: _Array) -> _F64:
    """Inverse of chol_vec: [n] or [N, n] → AᵀA, [m, m] or [N, m, m]. ShapeError when n is
    not m(m+1)/2; NonFiniteError."""

def mandel(s: _Array) -> _F64:
    """Mandel vector (eq. 5) of symmetric matrices: diagonal, then √2 × off-diagonals by
    offset, so ‖vec(S)‖ = ‖S‖_F. NotSymmetricError, ShapeError."""

def unmandel(v: _Array) -> _F64:
    """Inverse of mandel: [n] or [N, n] → symmetric [m, m] or [N, m, m]."""

def log_map(p: _Array, q: _Array) -> _F64:
    """Log_P(Q) = P^½ logm(P^-½ Q P^-½) P^½ (eq. 3), base point first; batches broadcast.
    NotSpdError (index 0: P, 1: Q), NumericalOverflowError."""

def exp_map(p: _Array, h: _Array) -> _F64:
    """Exp_P(H) = P^½ expm(P^-½ H P^-½) P^½ (eq. 2), base point first; SPD for symmetric H.
    NotSpdError, NotSymmetricError, NumericalOverflowError."""

def logm(x: _Array) -> _F64:
    """Principal matrix logarithm of SPD matrices. NotSpdError."""

def expm(x: _Array) -> _F64:
    """Matrix exponential of symmetric matrices (SPD). NumericalOverflowError above e^709."""

def sqrtm(x: _Array) -> _F64:
    """SPD square root of SPD matrices. NotSpdError."""

def nearest_spd(x: _Array, min_eigenvalue: float = 1e-9) -> _F64:
    """Nearest SPD matrix (Frobenius) with eigenvalues ≥ min_eigenvalue and ≥ 2·10⁻¹⁴ ρ:
    the result always passes check_spd. An explicit, opt-in projection."""

def check_spd(x: _Array) -> None:
    """Raises NotSpdError (index, min_eigenvalue) unless λ_min > 10⁻¹⁴ ρ(X) for every
    matrix, NotSymmetricError, NonFiniteError, ShapeError."""

def is_spd(x: _Array) -> bool | npt.NDArray[np.bool_]:
    """check_spd as a bool (or [N] bools); never raises."""

def karcher_mean(xs: _Array, tol: float = 1e-10, max_iter: int = 200) -> tuple[_F64, int]:
    """Affine-invariant mean of [N, m, m] SPD matrices and the iterations it took (iterated
    to tol). ConvergenceError after max_iter."""

def distance(a: _Array, b: _Array, metric: _Metric | str = "affine_invariant") -> float | _F64:
    """Distance between SPD matrices (batches broadcast): "log_euclidean",
    "affine_invariant", "jbld" or "jbld_squared". InvalidParameterError for other names."""

def gmr(
    weights: _Array,
    means: _Array,
    covariances: _Array,
    inputs: _Array,
    in_dims: list[int],
    out_dims: list[int],
) -> tuple[_F64, _F64]:
    """GMR (eqs. 7–10) of a mixture given by its parameters: the conditional mean [Q, O] and
    covariance [Q, O, O] of out_dims given inputs [Q, len(in_dims)]. NumericalOverflowError
    where every component's density underflows."""

@final
class Gmm:
    """Gaussian mixture with full covariances fitted by EM (log-sum-exp, regularised)."""

    def __new__(
        cls,
        n_components: int,
        *,
        max_iter: int = 100,
        tol: float = 1e-6,
        reg_covar: float = 1e-6,
        init: _Init | str = "equal_bins",
        seed: int = 0,
    ) -> Gmm: ...
    def fit(self, data: _Array) -> Gmm:
        """Fits to data [N, D]; returns self. ConvergenceError if a component collapses."""
    def fit_from(self, data: _Array, weights: _Array, means: _Array, covariances: _Array) -> Gmm:
        """Runs EM from given initial parameters; returns ``self``."""
    def score(self, data: _Array) -> float:
        """Mean per-sample log-likelihood of data [N ≥ 1, D]."""
    def predict_proba(self, data: _Array) -> _F64:
        """Posterior responsibilities [N, G]."""
    def regress(self, inputs: _Array, in_dims: list[int], out_dims: list[int]) -> tuple[_F64, _F64]:
        """GMR of the fitted model: conditional mean ``[Q, O]`` and covariance ``[Q, O, O]``."""
    @property
    def n_components(self) -> int:
        """Number of mixture components G."""
    @property
    def weights(self) -> _F64:
        """Mixing weights π_g, shape [G] (after a fit)."""
    @property
    def means(self) -> _F64:
        """Component means μ_g, shape [G, D] (after a fit)."""
    @property
    def covariances(self) -> _F64:
        """Component covariances Σ_g, shape [G, D, D] (after a fit)."""
    @property
    def log_likelihood_history(self) -> _F64:
        """Mean per-sample log-likelihood at the start of each EM iteration."""
    @property
    def n_iter(self) -> int:
        """EM iterations the last fit ran."""
    @property
    def converged(self) -> bool:
        """Whether the last fit met its tolerance."""

class _NumericsInfo(TypedDict):
    kernel_simd: str
    threads: int
    subnormals_flushed: bool

def numerics_info() -> _NumericsInfo:
    """How this process runs the KMP numerics: the kernel loops' instruction set, faer's
    threads for large systems, whether subnormals are flushed to zero."""

@final
class Kmp:
    """Kernelized Movement Primitive over reference points (inputs [N, b], means [N, n],
    covariances [N, n, n]); None for sigma_f2 / r means "from the data". A system of more than
    32768 rows (points × outputs) is a ProblemTooLargeError before any allocation."""

    def __new__(
        cls,
        inputs: _Array,
        means: _Array,
        covariances: _Array,
        *,
        sigma_f2: float | None = None,
        r: float | None = None,
        lam: float = 1.0,
        lambda_c: float | None = None,
        insert_mode: _InsertMode | str = "append",
    ) -> Kmp: ...
    def add_points(self, inputs: _Array, means: _Array, covariances: _Array | None = None) -> None:
        """Inserts desired points (eq. 15): the stored factor is block-extended, not refit."""
    def clear_points(self) -> None:
        """Drops the inserted points; back to the prior without a solve."""
    @overload
    def predict(self, queries: _Array, return_cov: Literal[False] = False) -> _F64:
        """Mean ``[Q, n]`` (and covariance ``[Q, n, n]`` when ``return_cov``) at ``queries`` ``[Q,
        b]``."""
    @overload
    def predict(self, queries: _Array, return_cov: Literal[True]) -> tuple[_F64, _F64]: ...
    @overload
    def predict(self, queries: _Array, return_cov: bool) -> Any: ...
    @property
    def sigma_f2(self) -> float:
        """Kernel signal variance σf² (from the data when not given)."""
    @property
    def r(self) -> float:
        """Kernel length scale r (from the input spacing when not given)."""
    @property
    def lam(self) -> float:
        """Regularisation λ of the mean prediction."""
    @property
    def lambda_c(self) -> float:
        """Regularisation λ_c of the covariance prediction."""
    @property
    def insert_mode(self) -> str:
        """How added points combine with the reference: "append" or "replace"."""
    @property
    def n_points(self) -> int:
        """Points of the KMP system: the reference plus the added ones."""
    @property
    def n_added(self) -> int:
        """Points added by ``add_points`` (via-points)."""
    @property
    def input_dim(self) -> int:
        """Input dimension."""
    @property
    def output_dim(self) -> int:
        """Output dimension."""

@final
class SpdSkill:
    """Algorithm 1 over SPD outputs: SPD → R^n (Cholesky or Riemannian), GMM/GMR, KMP."""

    def copy(self) -> SpdSkill:
        """An independent copy (its adaptation included): adapting one never changes the other."""
    @staticmethod
    def learn(inputs: _Array, spd: _Array, **options: Unpack[_SpdLearnOptions]) -> SpdSkill:
        """Learns from inputs [L, T, b] and SPD matrices [L, T, m, m]; options and their
        defaults: LEARN_DEFAULTS."""
    def adapt(self, inputs: _Array, spd: _Array, covariances: _Array | None = None) -> None:
        """Inserts desired SPD points: ``inputs [k, b]``, ``spd [k, m, m]`` (or one ``[m, m]``),
        Euclidean covariances as a scalar, ``[n, n]`` or ``[k, n, n]``."""
    def clear_adaptation(self) -> None:
        """Drops every adaptation: back to the learned prior."""
    def predict(self, inputs: _Array) -> _F64:
        """SPD predictions ``[Q, m, m]`` at ``inputs [Q, b]``."""
    def predict_adapted(
        self, inputs: _Array, spd: _Array, queries: _Array, covariances: _Array | None = None
    ) -> _F64:
        """SPD predictions [Q, m, m] at ``queries`` of the skill adapted to ``spd`` [k, m, m]
        at ``inputs`` [k, b]; the skill is not changed (its stored factor is shared)."""
    def predict_saturated(
        self,
        queries: _Array,
        low: float,
        high: float,
        inputs: _Array | None = None,
        spd: _Array | None = None,
        covariances: _Array | None = None,
    ) -> tuple[_F64, int]:
        """``(profile [Q, m, m], n_saturated)``: predictions (adapted when ``inputs``/``spd``
        are given) with eigenvalues saturated to [low, high] instead of SPD-checked."""
    def predict_euclidean(self, inputs: _Array) -> tuple[_F64, _F64]:
        """Euclidean mean ``[Q, n]`` and covariance ``[Q, n, n]`` at ``inputs [Q, b]``."""
    def to_euclidean(self, spd: _Array) -> _F64:
        """Euclidean vectors ``[N, n]`` of SPD matrices ``[N, m, m]`` under the skill's mapping."""
    def from_euclidean(self, vectors: _Array) -> _F64:
        """SPD matrices ``[N, m, m]`` of Euclidean vectors ``[N, n]``."""
    def to_json(self) -> str:
        """The skill as JSON text (the skill file format, ``docs/skill-format.md``)."""
    @staticmethod
    def from_json(text: str) -> SpdSkill:
        """A skill from JSON text; ``SkillFormatError`` if corrupt or of another format version."""
    def save(self, path: str | PathLike[str]) -> None:
        """Writes the skill file to ``path``."""
    @staticmethod
    def load(path: str | PathLike[str]) -> SpdSkill:
        """Reads the skill file at ``path``; ``SkillFormatError`` when corrupt."""
    @property
    def mapping(self) -> str:
        """``"cholesky"`` or ``"riemannian"``: the map of the SPD outputs to Euclidean space."""
    @property
    def base(self) -> _F64 | None:
        """Karcher mean of the demonstrations (base of the log map), ``None`` under Cholesky."""
    @property
    def matrix_dim(self) -> int:
        """m of the m×m SPD outputs."""
    @property
    def input_dim(self) -> int:
        """Input dimension."""
    @property
    def n_added(self) -> int:
        """Via-points added by ``adapt`` (cleared by ``clear_adaptation``)."""
    @property
    def sigma_f2(self) -> float:
        """Kernel signal variance σf² of the KMP."""
    @property
    def r(self) -> float:
        """Kernel length scale r of the KMP."""
    @property
    def reference(self) -> tuple[_F64, _F64, _F64]:
        """GMR reference in Euclidean space: ``(inputs [T, b], means [T, n], covariances [T, n,
        n])``."""

@final
class TrajectorySkill:
    """Algorithm 1 over vector outputs (e.g. positions over time)."""

    def copy(self) -> TrajectorySkill:
        """An independent copy (its adaptation included): adapting one never changes the other."""
    @staticmethod
    def learn(inputs: _Array, outputs: _Array, **options: Unpack[_LearnOptions]) -> TrajectorySkill:
        """Learns from inputs [L, T, b] and outputs [L, T, n]; options and their defaults:
        LEARN_DEFAULTS (without mapping)."""
    def adapt(self, inputs: _Array, outputs: _Array, covariances: _Array | None = None) -> None:
        """Inserts desired points: ``inputs [k, b]``, ``outputs [k, n]``, covariances as for
        ``SpdSkill.adapt``."""
    def clear_adaptation(self) -> None:
        """Drops every adaptation: back to the learned prior."""
    def predict(self, inputs: _Array) -> _F64:
        """Mean prediction ``[Q, n]`` at ``inputs [Q, b]``."""
    def predict_adapted(
        self, inputs: _Array, outputs: _Array, queries: _Array, covariances: _Array | None = None
    ) -> _F64:
        """Mean [Q, n] at ``queries`` of the skill adapted to ``outputs`` [k, n] at
        ``inputs`` [k, b]; the skill is not changed."""
    def predict_with_covariance(self, inputs: _Array) -> tuple[_F64, _F64]:
        """Mean ``[Q, n]`` and covariance ``[Q, n, n]``."""
    def to_json(self) -> str:
        """The skill as JSON text (the skill file format, ``docs/skill-format.md``)."""
    @staticmethod
    def from_json(text: str) -> TrajectorySkill:
        """A skill from JSON text; ``SkillFormatError`` if corrupt or of another format version."""
    def save(self, path: str | PathLike[str]) -> None:
        """Writes the skill file to ``path``."""
    @staticmethod
    def load(path: str | PathLike[str]) -> TrajectorySkill:
        """Reads the skill file at ``path``; ``SkillFormatError`` when corrupt."""
    @property
    def input_dim(self) -> int:
        """Input dimension."""
    @property
    def output_dim(self) -> int:
        """Output dimension."""
    @property
    def n_added(self) -> int:
        """Via-points added by ``adapt`` (cleared by ``clear_adaptation``)."""
    @property
    def sigma_f2(self) -> float:
        """Kernel signal variance σf² of the KMP."""
    @property
    def r(self) -> float:
        """Kernel length scale r of the KMP."""
    @property
    def reference(self) -> tuple[_F64, _F64, _F64]:
        """The GMR reference the KMP was fitted to: ``(inputs, means, covariances)``."""

def bounded_exp_map(base: _Array, coordinates: _Array, scale: float, max_log_ratio: float) -> _F64:
    """K = P^½ expm(clip(S)) P^½ with S = unmandel(scale · coordinates), eigenvalues of S
    clipped to ±max_log_ratio: SPD for any finite coordinates. Raises NonFiniteError,
    NotSpdError (base), ShapeError, InvalidParameterError."""

def saturate_eigenvalues(x: _Array, low: float, high: float) -> tuple[_F64, int]:
    """Eigenvalues of one [m, m] or a batch [N, m, m] of symmetric matrices saturated to
    [low, high] (one eigen-decomposition each); returns the result and how many changed."""

@final
class ControllerGains:
    """Gains of the Cartesian impedance controller, shared by the native runner and the NumPy
    reference (``kmpgym.sim.reference``): the defaults live here only."""

    def __new__(
        cls,
        damping_ratio: float = 1.0,
        rotational_stiffness: float = 40.0,
        posture_stiffness: float = 5.0,
        inertia_every: int = 10,
    ) -> ControllerGains: ...
    @property
    def damping_ratio(self) -> float:
        """Modal damping ratio ζ of the translational impedance."""
    @property
    def rotational_stiffness(self) -> float:
        """Orientation stiffness (N·m/rad), critically damped with unit inertia."""
    @property
    def posture_stiffness(self) -> float:
        """Nullspace joint stiffness towards the posture (N·m/rad)."""
    @property
    def inertia_every(self) -> int:
        """Control steps between refreshes of the task-space inertia, nullspace and damping."""

@final
class PressRule:
    """What counts as a press, and as an exploded simulation (both runners read it)."""

    def __new__(
        cls, threshold: float, hold_time: float, travel_limit: float, max_joint_speed: float
    ) -> PressRule: ...
    @property
    def threshold(self) -> float:
        """Travel (m) past which the button counts as pressed."""
    @property
    def hold_time(self) -> float:
        """Seconds the travel must stay past the threshold."""
    @property
    def travel_limit(self) -> float:
        """|travel| (m) beyond which the state is not physical."""
    @property
    def max_joint_speed(self) -> float:
        """Joint speed (rad/s) beyond which the simulation counts as exploded."""

@final
class ExecutionState:
    """The state of an execution so far: named fields, the same for both runners."""

    def __new__(
        cls,
        pressed: bool,
        max_travel: float,
        hold_time: float,
        peak_force: float,
        failure: str | None = None,
        steps: int = 0,
    ) -> ExecutionState: ...
    @property
    def pressed(self) -> bool:
        """Whether the travel stayed past the threshold for the hold time (and nothing failed)."""
    @property
    def max_travel(self) -> float:
        """Largest button travel (m)."""
    @property
    def hold_time(self) -> float:
        """Longest continuous time (s) past the threshold."""
    @property
    def peak_force(self) -> float:
        """Largest contact force (N) between peg and cap."""
    @property
    def failure(self) -> str | None:
        """Why the execution was cut short, if it was."""
    @property
    def steps(self) -> int:
        """Control steps executed."""
    @staticmethod
    def failed(reason: str) -> ExecutionState:
        """An execution that could not run at all (``reason`` in ``failure``, nothing pressed)."""
    def with_failure(self, reason: str) -> ExecutionState:
        """This state with the execution failed for ``reason`` (not pressed, the rest kept)."""
    def as_dict(self) -> dict[str, bool | float | str | None]:
        """The fields without ``steps``."""
    def __eq__(self, value: object, /) -> bool: ...

@final
class NativeEpisode:
    """One push-button execution on a ``(mujoco.MjModel, mujoco.MjData)`` pair, stepped by
    the Rust runner on the wheel's own libmujoco (segment by segment)."""

    def __new__(
        cls,
        model: Any,
        data: Any,
        library: str,
        gains: ControllerGains,
        rule: PressRule,
        posture: Sequence[float],
        record: bool = False,
    ) -> NativeEpisode: ...
    def run(self, p_d: _Array, v_d: _Array, stiffness: _Array) -> int:
        """Runs one segment ([S, 3], [S, 3], [S, 3, 3]); returns the steps executed."""
    def state(self) -> ExecutionState:
        """The state of the execution so far."""
    def read_contact(
        self,
        since: int,
        filter_steps: int,
        threshold: float,
        side: tuple[tuple[float, float, float], float, int] | None = None,
    ) -> tuple[float, list[float], float | None, list[float] | None, float | None] | None:
        """The sensed contact from the recorded rows (``None`` unless ``record``)."""
    def traces(self, since: int = 0) -> dict[str, _F64] | None:
        """Recorded traces from control step ``since`` on (``None`` unless ``record``)."""
    @property
    def mujoco_version(self) -> int:
        """``mj_version()`` of the library the runner uses."""

def solve_ik_native(
    model: Any,
    data: Any,
    library: str,
    target: Sequence[float],
    home: Sequence[float],
    quat: Sequence[float] | None = None,
    iterations: int = 200,
) -> tuple[float, float, float, float, float, float, float]:
    """Joint angles putting the tcp at ``target`` (damped least squares from ``home``, as
    ``kmpgym.sim.reference.solve_ik``); ``data`` is overwritten as scratch."""

def run_native_batch(
    episodes: list[NativeEpisode],
    p_d: list[_Array],
    v_d: list[_Array],
    stiffness: list[_Array],
    threads: int | None = None,
) -> list[int]:
    """One segment per episode, in parallel native threads with the GIL released."""
