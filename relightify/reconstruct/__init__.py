"""Reconstruction from photos (detect, fit, unwrap, complete, export: one module each).

So far: ``relightify.reconstruct.unwrap``, which the evaluation's yaw protocol uses.
"""
