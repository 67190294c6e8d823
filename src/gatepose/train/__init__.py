"""gatepose.train"""
