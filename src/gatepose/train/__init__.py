"""gatepose.train: Ultralytics YOLO-pose training (the only package importing torch/Ultralytics).

- ``dataset_yaml``: ``build_dataset`` (symlinked Ultralytics pose dataset, kpt_oks_sigmas)
- ``config``: ``CurriculumConfig`` / ``StageConfig`` / ``load_curriculum``
- ``curriculum``: ``train_curriculum`` (sigma curriculum 0.25 -> 0.05 -> 0.025, resumable)
- ``offline``: ``prepare_offline`` (no network during training/validation)
- ``ultralytics_val``: Ultralytics' PoseValidator with our sigmas and threads

Nothing is imported at package import time; import the submodules.
"""
