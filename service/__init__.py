"""The service around the analysis: the command line (:mod:`service.cli`), the HTTP API
(:mod:`service.api`), the job queue (:mod:`service.queue`) and store (:mod:`service.store`),
a job's run (:mod:`service.runs`), the parameter table (:mod:`service.params`) and the
exporters (:mod:`service.export`). It uses :mod:`analysis`, which never imports it; the
layers point one way (pyproject.toml's import contract).
"""
