"""Robot execution of plans (CONTRACT.md §5) with the simulated UR5e and its suction tool.

* :mod:`~scl.execution.gt_plan` — ground-truth plans from a (target, initial) scene pair;
* :mod:`~scl.execution.grasps` — where the suction cup can seal on each catalog shape;
* :mod:`~scl.execution.planning_scene` — collision checks of arm configurations;
* :mod:`~scl.execution.regrasp` — grasp and re-grasp (via the table) search for one step;
* :mod:`~scl.execution.executor` — open- and closed-loop execution, faults, one or two arms;
* :mod:`~scl.execution.result` — ``EpisodeResult`` and ``result.json`` (CONTRACT.md §5b).

Plans themselves (``Plan``, ``PlanStep``, strict ``plan.json`` I/O) live in
:mod:`scl.planning.plan`.
"""
