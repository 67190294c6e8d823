"""gatepose.evaluation"""
