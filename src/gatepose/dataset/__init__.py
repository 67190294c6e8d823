"""gatepose.dataset: the TII flight format (``tii``), YOLO-pose label TXT (``labels``), COCO JSON (``coco``)."""
