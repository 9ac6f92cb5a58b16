"""Reports of run directories: a self-contained HTML page, fleet animations, the thesis' figures.

``writer.write_report(DIR)`` writes ``DIR/report.html`` (a sweep store gets a
distribution report); ``animate(RUN_DIR, out)`` writes a GIF or MP4 of the fleet;
``render_thesis_figures(outcomes_by_scenario, out_dir)`` redraws the thesis' figures.
"""

from __future__ import annotations
