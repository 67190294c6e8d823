"""gatepose.dataset"""
