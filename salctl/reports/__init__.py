"""Reports rebuilt from the results database alone.

- `salctl.reports.tables`: which runs form which procedure (column) and the paper's Tables 1, 4
  and 5 (millions of a task's samples consumed by gradient updates up to the first evaluation
  with success >= the threshold), plus final success per task with an IQM aggregate; rendered
  as Markdown, CSV, LaTeX or long-form JSON.
- `salctl.reports.stats`: the IQM and its stratified-bootstrap interval (rliable's method).
- `salctl.reports.curves`: mean success over tasks against env steps per task, one line per
  procedure, per domain and combined (the paper's Figures 2, 3 and 6).

Nothing here is imported by ``salctl --help``: pandas and matplotlib load with these modules.
"""
