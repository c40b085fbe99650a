"""Reports of closed-loop runs, the same for the in-process simulator and the ROS bringup.

What is where:

* :mod:`.summary` - :func:`metrics` of a run, ``metrics.json`` (:func:`write_metrics`)
  and the Markdown summary (:func:`write_summary`);
* :mod:`.plots` - the PNG figures (:func:`write_plots`, matplotlib).
"""
from .plots import write_plots
from .summary import THESIS_TABLE_4_3, metrics, write_metrics, write_summary

__all__ = ["THESIS_TABLE_4_3", "metrics", "write_metrics", "write_plots", "write_summary"]
