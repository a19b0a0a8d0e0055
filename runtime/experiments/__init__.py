"""Experiments on top of the applications: the seed's reproduction report and surveys."""
