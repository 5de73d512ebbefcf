"""The sweep's report (method §10-11): our numbers beside the paper's, and the paper's claims
judged on them.

- :mod:`~ffrepro.report.jobs`: the job folder's format, its writers (the pipeline's) and its
  readers (the report's, the study's, the calibration's), with keyword-only records;
- :mod:`~ffrepro.report.tables`: Table 2, the convergence table, the attribution table, Fig. 8's
  numbers and the contrasts the claims compare;
- :mod:`~ffrepro.report.claims`: each claim's verdict, a pure function of table rows;
- :mod:`~ffrepro.report.paper`: the paper's published numbers;
- :mod:`~ffrepro.report.plots`: the drawings (Fig. 8-11, a job's own PNGs, the lake);
- :mod:`~ffrepro.report.build`: ``stage=report``, wiring them into ``reports/<name>/``.

The package sits above the stages (it computes a damaged job file or Fig. 9's trace again through
them) and below the pipeline, which writes each job's folder through :mod:`~ffrepro.report.jobs`.
"""
