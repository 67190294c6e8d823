"""gatepose.runtime"""
