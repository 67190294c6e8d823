"""Keep Ultralytics off the network: local config dir, fonts in place, settings off.

Ultralytics reaches for the network in a few places during training and validation:
``check_font`` downloads Arial.ttf from github.com on every dataset check (even with
``YOLO_OFFLINE=1``), ``check_pip_update_available`` asks PyPI, the events/hub
callbacks send telemetry when settings ``sync`` is on. ``prepare_offline`` closes
each of them through Ultralytics' own settings and environment variables:

- ``YOLO_CONFIG_DIR`` -> a project-local folder (never the user's home), set before
  Ultralytics is imported (it reads it at import time); DDP workers inherit it.
- ``YOLO_OFFLINE=1`` -> ``ultralytics.utils.ONLINE`` is False (no PyPI check, no events).
- a TTF (matplotlib's DejaVuSans) as ``$YOLO_CONFIG_DIR/Ultralytics/Arial.ttf`` and
  ``Arial.Unicode.ttf`` -> ``check_font`` finds it and never downloads.
- settings ``sync`` and the logger integrations off.

AMP is not checked on CPU (``check_amp`` returns at once); callers pass ``amp=False``
there anyway.
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

__all__ = ["prepare_offline", "default_config_dir", "set_torch_threads"]

_FONTS = ("Arial.ttf", "Arial.Unicode.ttf")
_SETTINGS_OFF = {"sync": False, "clearml": False, "comet": False, "dvc": False,
                 "mlflow": False, "raytune": False, "tensorboard": False, "wandb": False,
                 "vscode_msg": False, "openvino_msg": False}


def default_config_dir(out_dir: str | Path | None = None) -> Path:
    """Where Ultralytics' settings and fonts go: ``$YOLO_CONFIG_DIR`` if the user set it,
    else ``<out_dir>/.yolo`` (or ``./runs/.yolo`` without an output folder)."""
    if os.environ.get("YOLO_CONFIG_DIR"):
        return Path(os.environ["YOLO_CONFIG_DIR"]).expanduser().resolve()
    base = Path(out_dir) if out_dir is not None else Path("runs")
    return (base / ".yolo").resolve()


def _place_fonts(folder: Path) -> list[Path]:
    import matplotlib

    src = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"
    folder.mkdir(parents=True, exist_ok=True)
    placed = []
    for name in _FONTS:
        dst = folder / name
        if not dst.exists():
            tmp = dst.with_name(dst.name + f".tmp{os.getpid()}")
            shutil.copyfile(src, tmp)
            os.replace(tmp, dst)
        placed.append(dst)
    return placed


def prepare_offline(config_dir: str | Path | None = None) -> Path:
    """Configure Ultralytics so training/validation never open a network connection.

    Call before the first ``import ultralytics`` when possible (it reads
    ``YOLO_CONFIG_DIR`` and ``YOLO_OFFLINE`` at import). If Ultralytics is already
    imported (e.g. by another module in the same process), the fonts are also placed in
    the config dir it chose and registered with matplotlib's font list (where
    ``check_font`` looks next), and its ``ONLINE`` flags are cleared.

    Returns the Ultralytics settings folder (``<config_dir>/Ultralytics``).
    """
    already = "ultralytics" in sys.modules
    cfg = Path(config_dir).resolve() if config_dir is not None else default_config_dir()
    if not os.environ.get("YOLO_CONFIG_DIR") and not already:
        os.environ["YOLO_CONFIG_DIR"] = str(cfg)
    os.environ["YOLO_OFFLINE"] = "1"
    folder = cfg / "Ultralytics"
    fonts = _place_fonts(folder)

    import ultralytics.utils as uu
    import ultralytics.utils.checks as uchecks

    user_dir = Path(uu.USER_CONFIG_DIR)
    if user_dir.resolve() != folder.resolve():
        # Imported before us: register our TTFs under the Arial names with matplotlib,
        # whose cached font list check_font searches by file name before downloading.
        from matplotlib import font_manager

        known = {f.fname for f in font_manager.fontManager.ttflist}
        for f in fonts:
            if str(f) not in known:
                font_manager.fontManager.addfont(str(f))
    # Imported before YOLO_OFFLINE was set: the import-time DNS probe may have said online.
    for mod in (uu, uchecks):
        if getattr(mod, "ONLINE", False):
            mod.ONLINE = False
    try:
        import ultralytics.utils.events as uevents

        if getattr(uevents, "ONLINE", False):
            uevents.ONLINE = False
    except ImportError:
        pass
    settings = uu.SETTINGS
    changes = {k: v for k, v in _SETTINGS_OFF.items() if k in settings and settings[k] != v}
    if changes:
        settings.update(changes)
    return folder


def set_torch_threads(n: int | None) -> None:
    """Set torch's intra-op threads (Ultralytics resets them to ``cpu_count - 1`` =
    1 on a 2-core machine in ``select_device``; 2 train about 1.65x faster)."""
    if n is None or n < 1:
        return
    import torch

    if torch.get_num_threads() != n:
        torch.set_num_threads(n)


def thread_callbacks(n: int | None) -> dict:
    """Ultralytics callbacks that (re)apply ``set_torch_threads(n)`` after its
    ``select_device`` ran (trainer setup, validator start, predictor start)."""
    def cb(_obj) -> None:
        set_torch_threads(n)

    return {"on_pretrain_routine_start": [cb], "on_train_start": [cb], "on_val_start": [cb],
            "on_predict_start": [cb]}
