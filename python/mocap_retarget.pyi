"""Type stubs of mocap_retarget (the PyO3 module built from python/src)."""

from os import PathLike
from typing import Any, Callable, Optional, Tuple, Union, overload, Literal

import numpy as np
import numpy.typing as npt

__version__: str

_Path = Union[str, PathLike[str]]
_F64 = npt.NDArray[np.float64]

class MocapError(ValueError):
    """Bad input (motion, marker set, robot, parameter, array); the message is the CLI's."""

class Motion:
    """A loaded, gap-filled motion (metres, z-up). Made by `load`."""
    @property
    def path(self) -> str: ...
    @property
    def fps(self) -> float: ...
    @property
    def frames(self) -> int: ...
    @property
    def labels(self) -> list[str]: ...
    @property
    def format(self) -> str:
        """`c3d`, `asf-amc` or `bvh`."""
    @property
    def warnings(self) -> list[str]: ...
    @property
    def positions(self) -> _F64:
        """(T, K, 3) float64, metres, z-up, gaps filled (a marker with no valid sample: NaN)."""
    @property
    def filled(self) -> dict[str, int]:
        """Samples filled per label (§1.3)."""

def load(
    path: _Path,
    *,
    asf: Optional[_Path] = None,
    fps: Optional[float] = None,
    up: Optional[Literal["y", "z"]] = None,
    units: Optional[str] = None,
) -> Motion:
    """Reads a .c3d, .amc (its .asf beside it, or `asf=`) or .bvh file and fills its gaps.

    Raises OSError (FileNotFoundError, …) for file-system failures, MocapError otherwise."""

class Problem:
    """f (§6) and G (§10) of genomes W (M × C row-major, L = M·C genes) on every frame."""
    def __init__(
        self,
        motion: Union[Motion, _Path],
        markers: str = "full20",
        fitness: str = "ejdm",
        robot: str = "ur5",
        backend: Literal["auto", "cpu", "cpu-ref", "gpu"] = "auto",
        bias: bool = False,
        angle_filter: Optional[float] = None,
        feasibility: str = "off",
        time_scale: float = 1.0,
        *,
        velocity: Literal["weighted", "kinematic"] = "weighted",
        velocity_weight: float = 1.0,
        jl_gamma: float = 0.5,
        jl_mode: Literal["scale", "clamp"] = "scale",
        motion_weight: float = 0.0,
        motion_gain: float = 1.0,
        smooth: float = 0.0,
        place: Literal["fixed", "auto"] = "fixed",
        mapping: Literal["linear", "free"] = "linear",
        constraints: str = "all",
        floor: Optional[float] = 0.0,
        angles: Literal["z", "xyz"] = "z",
        scale: Union[float, str, None] = None,
        root_mode: Literal["frame", "first"] = "frame",
        root_offset: Tuple[float, float, float] = (0.0, 0.0, 0.0),
        smooth_velocity: bool = True,
        base: Optional[str] = None,
        tip: Optional[str] = None,
        robot_extra: Optional[_Path] = None,
    ) -> None: ...
    @property
    def n_genes(self) -> int:
        """L = M × C."""
    @property
    def weights_shape(self) -> Tuple[int, int]:
        """(M, C)."""
    @property
    def frames(self) -> int: ...
    @property
    def markers(self) -> list[str]: ...
    @property
    def joint_names(self) -> list[str]: ...
    @property
    def backend(self) -> str:
        """The evaluator's description, e.g. `cpu (f32, 2 threads, avx2)`."""
    @property
    def feasibility(self) -> str: ...
    def features(self) -> dict[str, Any]:
        """q (T, n, 3), qd (T, n, 3), theta (T, C) float64 arrays; fps; names."""
    @overload
    def evaluate(self, genomes: _F64, with_violations: Literal[False] = False) -> _F64: ...
    @overload
    def evaluate(self, genomes: _F64, with_violations: Literal[True]) -> Tuple[_F64, _F64]: ...
    def evaluate(self, genomes: _F64, with_violations: bool = False) -> Union[_F64, Tuple[_F64, _F64]]:
        """f of each genome of a C-contiguous float64 (P, L) array: float64 (P,); with
        `with_violations=True` also G. Releases the GIL while the backend works."""
    @overload
    def gradient(self, genome: _F64, with_violations: Literal[False] = False) -> Tuple[float, _F64]: ...
    @overload
    def gradient(self, genome: _F64, with_violations: Literal[True]) -> Tuple[float, _F64, float, _F64]: ...
    def gradient(self, genome: _F64, with_violations: bool = False) -> Any:
        """(f, ∇f) of one genome (L,), exact (§13); with `with_violations=True` also (G, ∇G)."""
    def gradients(self, genomes: _F64, with_violations: bool = False) -> dict[str, _F64]:
        """Batch: f (P,), grad (P, L), g (P,), grad_g (P, L)."""
    def report(self, genome: _F64) -> dict[str, Any]:
        """The f64 reference report of one genome: fitness_ref, mean_D/V/E, metrics,
        feasibility, verdict (as `evaluate --json`)."""
    def joint_angles(self, genome: _F64) -> _F64:
        """θ̂ per frame, (T, M)."""
    def one_to_one(self) -> _F64:
        """The one-to-one genome (L,) (needs n = M virtual markers, e.g. arm6)."""
    def start(self) -> _F64:
        """Where the optimisers start (L,): 0, with bias=True the bias genes at home."""

class RunResult:
    """A finished optimisation (its results folder's files)."""
    @property
    def weights(self) -> _F64:
        """The best W, (M, C)."""
    @property
    def genome(self) -> _F64:
        """The best W as a genome (L,)."""
    @property
    def fitness(self) -> float: ...
    @property
    def trajectory(self) -> _F64:
        """θ̂ of the best W per frame, (T, M), rad."""
    @property
    def fps(self) -> float: ...
    @property
    def joint_names(self) -> list[str]: ...
    @property
    def feasibility(self) -> Optional[dict[str, Any]]: ...
    @property
    def verdict(self) -> Optional[str]: ...
    @property
    def logbook(self) -> dict[str, _F64]:
        """Columns run, gen, nevals, min, max, avg, std (ngrads, feasible, g_min if recorded)."""
    @property
    def best(self) -> dict[str, Any]:
        """best.json."""
    @property
    def summary(self) -> dict[str, Any]:
        """summary.json."""
    @property
    def config(self) -> dict[str, Any]:
        """config.toml."""
    @property
    def folder(self) -> Optional[str]: ...

def optimize(
    problem: Problem,
    optimizer: Literal["ga", "cmaes", "lbfgs"] = "lbfgs",
    evals: Optional[int] = None,
    runs: int = 1,
    seed: int = 1,
    out: Optional[_Path] = None,
    *,
    force: bool = False,
    resume: bool = False,
    checkpoint_every: int = 0,
    callback: Optional[Callable[[dict[str, Any]], None]] = None,
    # Every optimiser setting of the CLI, by the same name (optim::SETTINGS); None or absent
    # keeps the default, and a setting the optimiser does not read is refused.
    pop: Optional[int] = None,
    gens: Optional[int] = None,
    tournament: Optional[int] = None,
    cxpb: Optional[float] = None,
    mutpb: Optional[float] = None,
    indpb: Optional[float] = None,
    mu: Optional[float] = None,
    sigma: Optional[float] = None,
    init: Optional[Tuple[float, float]] = None,
    elite: Optional[int] = None,
    sigma0: Optional[float] = None,
    x0: Optional[float] = None,
    cma_full: Optional[bool] = None,
    starts: Optional[int] = None,
    grad_cost: Optional[float] = None,
) -> RunResult:
    """One optimisation as the CLI's `optimize` runs it (same seeds, same best.json). GIL
    released; Ctrl-C raises KeyboardInterrupt before the next batch."""

def load_result(folder: _Path) -> RunResult:
    """Reads a results folder written by `optimize`."""

class Trajectory:
    """A W applied to another take (`retarget`)."""
    @property
    def angles(self) -> _F64:
        """(T, M), rad."""
    @property
    def trajectory(self) -> _F64: ...
    @property
    def fps(self) -> float: ...
    @property
    def joint_names(self) -> list[str]: ...
    @property
    def fitness(self) -> float: ...
    @property
    def feasibility(self) -> dict[str, Any]: ...
    @property
    def verdict(self) -> str: ...
    @property
    def frames_verdict(self) -> str: ...
    @property
    def retime(self) -> dict[str, Any]: ...
    @property
    def summary(self) -> dict[str, Any]: ...

def retarget(
    motion: Union[Motion, _Path],
    result: Union[RunResult, _Path],
    *,
    retime: str = "follow",
    margin: float = 1.0,
    time_scale: Optional[float] = None,
    constraints: Optional[str] = None,
    floor: Optional[float] = None,
    no_floor: bool = False,
    markers: Optional[str] = None,
) -> Trajectory:
    """Applies a result's W to another take, as the CLI's `retarget` (no folder written)."""

def export(
    source: Union[RunResult, Trajectory],
    rate: Optional[float] = None,
    retime: str = "follow",
    *,
    margin: float = 1.0,
    format: Optional[Literal["csv", "json", "ros2", "urscript"]] = None,
    lead_in: Optional[float] = None,
    lookahead: float = 0.1,
    gain: float = 300.0,
    force: bool = False,
) -> dict[str, Any]:
    """The retimed samples (§14): time_s, performer_s, positions, velocities, accelerations,
    rate_hz, report, verdict, refused, joint_names (and text with `format`)."""

def playback(
    source: Union[RunResult, Trajectory],
    *,
    retime: str = "follow",
    margin: float = 1.0,
    substeps: int = 4,
    gravity_comp: bool = True,
) -> dict[str, Any]:
    """The rapier3d playback (§9) of the retimed samples, as `playback --json`: tracking,
    torque, violations, self_collision, feasibility, retime, verdict, plus arrays commanded,
    simulated, torque (N, M)."""

class Mapping:
    """A results folder's W applied to one frame of markers at a time, causally (SPEC §17):
    the marker set matched once to `labels`, θ low-passed by the causal form of the recorded
    angle filter, θ̂ = Wθ (+ b); a missing marker (NaN) holds its last position for 0.25 s."""

    def __init__(self, results_dir: Union[str, PathLike[str]], labels: list[str], fps: float = 120.0) -> None: ...
    def apply(self, markers: npt.NDArray[np.float64], t: Optional[float] = None) -> Optional[npt.NDArray[np.float64]]:
        """θ̂ (M,) of one frame of markers (K, 3), metres, z-up, NaN where missing; None when
        a needed marker has been missing for over 0.25 s."""
    @property
    def joint_names(self) -> list[str]: ...
    @property
    def robot(self) -> str: ...
    @property
    def angle_filter(self) -> Optional[float]: ...

class Limiter:
    """The online limiter (SPEC §17): each step plans a jerk-limited trajectory toward the
    target within vmax, amax, jmax (× margin) and the position limits; a target whose pose
    meets the floor or another link is not followed (the arm decelerates and holds)."""

    def __init__(
        self,
        robot: str,
        rate: float = 500.0,
        margin: float = 1.0,
        floor: Optional[float] = 0.0,
        start: Optional[list[float]] = None,
    ) -> None: ...
    def step(
        self, target: Optional[list[float]] = None, velocity: Optional[list[float]] = None
    ) -> npt.NDArray[np.float64]:
        """One control cycle; returns the command's positions (M,)."""
    @property
    def velocity(self) -> npt.NDArray[np.float64]: ...
    @property
    def acceleration(self) -> npt.NDArray[np.float64]: ...
    @property
    def events(self) -> dict[str, int]: ...
