"""gatepose.mapping"""
