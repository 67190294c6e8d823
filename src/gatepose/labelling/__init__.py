"""gatepose.labelling"""
