"""gatepose.synth"""
