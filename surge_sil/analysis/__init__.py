"""Offline analysis of recorded bags: metrics, figures and an HTML report."""
