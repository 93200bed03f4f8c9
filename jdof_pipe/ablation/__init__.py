"""The paper's ablation (Table 1) as a study over derived manifests: ``jdof-pipe ablation``.

``spec`` parses the manifest's ``ablation:`` section, ``expand`` derives one manifest per variant
and seed, ``run`` builds them through the runner (shared entries once), ``collect`` reads the
results back, ``table`` / ``verdict`` / ``markdown`` turn them into the table, the ordering checks
and ``docs/ABLATION.md``; ``publish`` writes those and the study's HTML report.
"""

from jdof_pipe.ablation.expand import Run, expand
from jdof_pipe.ablation.run import run_study
from jdof_pipe.ablation.spec import AblationSpec, Variant, load_ablation

__all__ = ["AblationSpec", "Run", "Variant", "expand", "load_ablation", "run_study"]
