"""The studies: functions that compose the packages into the analyses the CLI runs.

- :mod:`~busuq.studies.uq_study`: propagate a mass distribution through the bus model
  (``busuq uq run|sobol``) and its chunked Dask campaigns;
- :mod:`~busuq.studies.paper_study`: the paper's section-4 study (``busuq uq paper``);
- :mod:`~busuq.studies.fleet_distribution`: telematics trips to the fleet mass distribution
  (``busuq estimate fleet``);
- :mod:`~busuq.studies.robustness`: controllers per mass decile and under assumed
  distributions (``busuq evaluate --study robustness``);
- :mod:`~busuq.studies.benchmark`: every controller on the same paired episodes
  (``busuq evaluate --study benchmark``);
- :mod:`~busuq.studies.make_distributions` and
  :mod:`~busuq.studies.train_pretrained_estimator`: regenerate the shipped assets.

Design under uncertainty (:mod:`busuq.design`) and the controllers (:mod:`busuq.controllers`)
are packages of their own; evaluation and training helpers are :mod:`busuq.evaluation` and
:mod:`busuq.training`.
"""
