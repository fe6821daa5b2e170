"""Analysis of stored cubes (no kernel calls): reading cubes and their statuses
(:mod:`~pipeline.analysis.cubes`), seed statistics (:mod:`~pipeline.analysis.seeds`), the
finite-size extrapolation and disorder trends (:mod:`~pipeline.analysis.finite_size`, tables in
:mod:`~pipeline.analysis.finite_size_report`), clamping statistics
(:mod:`~pipeline.analysis.clamping`), the comparison with the paper
(:mod:`~pipeline.analysis.compare`) and tables of a cube (:mod:`~pipeline.analysis.report`)."""
