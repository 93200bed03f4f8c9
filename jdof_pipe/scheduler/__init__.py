"""Cluster execution: ``jdof-pipe submit`` renders one sbatch script per stage and chains them.

* :mod:`~jdof_pipe.scheduler.tasks`  which SLURM array tasks a stage's missing parts need
* :mod:`~jdof_pipe.scheduler.sbatch` the sbatch script of one stage (array, single or ``srun torchrun``)
* :mod:`~jdof_pipe.scheduler.jobs`   ``<entry>/slurm/``: scripts, per-task logs, ``jobs.json``
* :mod:`~jdof_pipe.scheduler.submit` walk the DAG, skip complete stages, ``sbatch --dependency=afterok``
* :mod:`~jdof_pipe.scheduler.status` job states from ``squeue`` (``scontrol`` for recently finished jobs)
"""
