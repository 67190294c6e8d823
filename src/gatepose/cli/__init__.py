"""gatepose.cli"""
