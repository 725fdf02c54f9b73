# Type stubs of psys._psys, the C++ half of the package psys (python/src).
from os import PathLike
from typing import Any, Mapping, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

__version__: str

Overrides = Union[None, Mapping[str, float], Sequence[str], str]

class BlowUp(RuntimeError):
    step: int             # the step whose result was invalid (1-based)
    time: float
    particle: int         # its index (-1: no particle at fault)
    particle_id: int      # its id
    reason: str
    force: Optional[str]  # the largest force kind on it at the last good state
    force_magnitude: float
    last_good_step: int

class Scene:
    name: str
    num_particles: int
    num_springs: int
    num_triangles: int
    num_planes: int
    num_drag_springs: int
    parameters: dict[str, float]
    toggles: dict[str, Any]
    recommended_integrator: Optional[str]
    external: str      # "none" | "center" | "gravity"
    collisions: str    # "none" | "force" | "impulse"
    area: bool
    repulsion: bool
    x: npt.NDArray[np.float64]       # (n, 2) view, writeable
    v: npt.NDArray[np.float64]       # (n, 2) view, writeable
    ids: npt.NDArray[np.int32]       # (n,) read-only view
    mass: npt.NDArray[np.float64]    # (n,) read-only view
    radius: npt.NDArray[np.float64]  # (n,) read-only view
    inv_mass: npt.NDArray[np.float64]  # (n,) read-only view (0 for locked particles)
    locked: npt.NDArray[np.bool_]    # (n,) read-only view
    springs: npt.NDArray[np.int32]   # (m, 2) read-only view
    triangles: npt.NDArray[np.int32] # (m, 3) read-only view
    bends: npt.NDArray[np.int32]     # (m, 3) read-only view
    drag_springs: npt.NDArray[np.int32]  # (m,) read-only view: each drag spring's particle
    # {array: {field: read-only view}} for particles, springs, triangles, bends,
    # planes, drag_springs (a drag spring's path: a list of (k, 3) [t, x, y] copies).
    def arrays(self) -> dict[str, dict[str, Any]]: ...
    # Every scene parameter is also a read-only attribute (time_step, gravity,
    # particle_mass, spring_stiffness, ...: see psys.parameters()).
    def __getattr__(self, name: str) -> float: ...
    def __len__(self) -> int: ...
    def with_parameters(self, **parameters: float) -> Scene: ...
    def to_json(self) -> str: ...
    def save(self, path: Union[str, PathLike]) -> None: ...
    def copy(self) -> Scene: ...

class Simulation:
    def __init__(self, scene: Scene, integrator: Optional[str] = None, dt: Optional[float] = None,
                 threads: int = 0, *, preconditioner: Optional[str] = None,
                 newton: Union[str, int] = "auto", newton_tolerance: float = 1e-2,
                 matrix_precision: str = "double", warm_start: str = "extrapolated",
                 require_convergence: bool = False, reorder_every: int = 100, pin_threads: bool = False,
                 grain: int = ..., serial_below: int = ..., profile: bool = False) -> None: ...
    def step(self, k: int = 1) -> None: ...
    time: float
    steps: int
    dt: float
    integrator: str
    threads: int
    reorders: int
    scene: Scene
    external: str
    collisions: str
    area: bool
    repulsion: bool
    solver: dict[str, Any]
    blow_up: Optional[dict[str, Any]]
    x: npt.NDArray[np.float64]
    v: npt.NDArray[np.float64]
    ids: npt.NDArray[np.int32]
    mass: npt.NDArray[np.float64]
    radius: npt.NDArray[np.float64]
    inv_mass: npt.NDArray[np.float64]
    locked: npt.NDArray[np.bool_]
    springs: npt.NDArray[np.int32]
    triangles: npt.NDArray[np.int32]
    bends: npt.NDArray[np.int32]
    drag_springs: npt.NDArray[np.int32]
    def arrays(self) -> dict[str, dict[str, Any]]: ...
    def __len__(self) -> int: ...
    def energy(self) -> dict[str, Any]: ...
    def forces(self) -> npt.NDArray[np.float64]: ...
    def profile(self) -> dict[str, Any]: ...
    def reorder(self) -> None: ...
    def checkpoint(self, path: Union[str, PathLike]) -> None: ...

def presets() -> list[dict[str, Any]]: ...
def preset(name: str, n: Optional[int] = None, set: Overrides = None) -> Scene: ...
def load_scene(path: Union[str, PathLike], set: Overrides = None, max_memory: float = 0.0) -> Scene: ...
def scene_from_json(text: str, source: str = "<string>", set: Overrides = None) -> Scene: ...
def parameters() -> list[dict[str, Any]]: ...
def integrators() -> list[str]: ...
def resume(path: Union[str, PathLike], threads: int = 0, pin_threads: bool = False, profile: bool = False,
           max_memory: float = 0.0) -> Simulation: ...
def _interrupt_all() -> None: ...
def _run(scene: Any, **options: Any) -> tuple: ...
def _scale(scene: str, **options: Any) -> list[dict[str, Any]]: ...
def _stability(scene: Union[str, PathLike], **options: Any) -> tuple: ...

class _AccuracyStudy:
    def __init__(self, scene: Any, integrators: Any, dt_range: tuple[float, float], points: int, duration: float,
                 reference: Any, repeats: int, options: dict[str, Any]) -> None: ...
    def done(self) -> bool: ...
    def next_runs(self) -> list[dict[str, Any]]: ...
    def add_results(self, results: list[tuple]) -> None: ...
    def rows(self) -> list[dict[str, Any]]: ...
    def csv(self) -> str: ...
    @staticmethod
    def timing_columns() -> list[str]: ...
