"""gatepose.dataset: the TII flight format (``tii``, with ``tii_layout``, ``tii_table``, ``tii_calib`` and the
per-sensor ``csv_raw/`` streams ``tii_raw``), YOLO-pose label TXT (``labels``), COCO JSON (``coco``)."""
