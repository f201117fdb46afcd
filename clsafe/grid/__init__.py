"""The book's whole grid as a DAG of tasks, run through an executor.

:func:`build_dag` makes a task of every stage call the chapters make, as
:func:`clsafe.pipeline.needs.book_needs` declares them for a profile (thesis Chapter 5's experiments,
the §4.1-§4.3 stages):

=================  ===============================================================  ==================
stage              one task per                                                     builds
=================  ===============================================================  ==================
``agent``          first agent (env, seed, variant: base, z sweep, PPO/TRPO pair)   ``agent``, ``test``
                   and its test episodes (base: also the random-policy baseline)
``trajectories``   (env, seed): the clean trajectory dataset                        ``trajectories``
``formula``        (env, seed, data): the sub-area solve of one dataset             ``formula``
``whole_area``     (env, seed, S): the whole-area procedure of chapters 03 and 06   ``whole_area``
``second_agent``   (env, seed, variant, repeat): a second agent and its test        ``agent``, ``test``
=================  ===============================================================  ==================

A formula is one task per dataset, not one per sub-area: :func:`clsafe.support.learn_support_in_subareas`
solves the sub-areas of one dataset together (and scores their union), and the grid already has
many datasets to run side by side. A formula task learns with ``support_workers = 1`` (one
process per task); the formula does not depend on it (``clsafe.support.subareas``).

Each task is a pure function of its config: :func:`run_task` calls the very pipeline function a
chapter calls (:mod:`clsafe.pipeline`), so every artifact has the key it has today and the result
does not depend on the executor. The task sets torch threads and seeds itself
(:func:`clsafe.executors._task_setup`) and records them under ``"task"`` in each built artifact's
``meta.json``. It hands its stage a profile naming a private scratch store (:meth:`clsafe.config.Profile.with_store`,
no training bars), into which its dependencies are unpacked,
and returns each artifact it built as the bytes of a tar of its folder, so workers need no shared
filesystem. The driver commits each tar with :func:`commit_artifact`: unpacked into a temporary
sibling and renamed into place, and skipped when the store already holds a complete copy, so a
retried or duplicated task never writes twice.

Before submitting a task the driver looks its artifacts up (:func:`clsafe.artifacts.observe` with
nothing allowed to build): a task whose artifacts are all complete is skipped, so the same
command resumes a killed grid. A worker killed mid-task is retried (Ray's ``max_retries``; the
local pool is restarted and its in-flight tasks re-submitted), resuming a training run from the
checkpoints in its scratch folder when it lands on the same machine. A task that raises fails the
run (:class:`GridTaskFailed`: the task, its config, the traceback); the tasks still running are
then killed (local: the pool's processes; Ray: ``ray.cancel(force=True)``) and nothing they were
building is committed; every artifact committed before stays, and the next run picks up there.

The rooms, each a floor above the one before: :mod:`~clsafe.grid.stages` (what a task of each stage
runs), :mod:`~clsafe.grid.costs` (the cost model), :mod:`~clsafe.grid.dag` (the DAG and its plan),
:mod:`~clsafe.grid.transport` (artifacts as tars), :mod:`~clsafe.grid.worker` (:func:`run_task`, and the
fault hook of the tests, ``CLSAFE_GRID_FAULT``) and :mod:`~clsafe.grid.driver` (:func:`run_grid`).
"""

from clsafe.grid.costs import COSTS_FILE, load_costs, task_core_seconds
from clsafe.grid.dag import Task, build_dag, format_plan, plan
from clsafe.grid.driver import GridResult, GridTaskFailed, run_grid
from clsafe.grid.stages import BUILDS, STAGE_FUNCTIONS, STAGES
from clsafe.grid.transport import commit_artifact, tar_artifact
from clsafe.grid.worker import FAULT_ENV, run_task

__all__ = [
    "Task",
    "GridTaskFailed",
    "GridResult",
    "STAGES",
    "build_dag",
    "run_grid",
    "run_task",
    "plan",
    "format_plan",
    "load_costs",
    "task_core_seconds",
    "tar_artifact",
    "commit_artifact",
]
