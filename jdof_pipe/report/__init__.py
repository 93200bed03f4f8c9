"""The HTML report: one self-contained page with metric tables, loss curves and sample pictures."""

from jdof_pipe.report.build import ReportInputs, build_report

__all__ = ["ReportInputs", "build_report"]
