"""Environments: ready-made problems for the paper's tasks."""
