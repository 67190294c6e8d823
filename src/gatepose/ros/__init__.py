"""gatepose.ros"""
