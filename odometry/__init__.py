"""Odometry for pseudo-labels (paper §III-B), as a library: the KLT front end
(:mod:`odometry.frontend`), the visual-inertial back end (:mod:`odometry.vio`), the learned
inertial odometer (:mod:`odometry.odometer`), two-stage fusion (:mod:`odometry.fusion`) and the
pipeline on one log (:mod:`odometry.pipeline`), with its parameters in :mod:`odometry.settings`.

It imports no service and no fleet plumbing (catalog, store, transport): the labeler runs it on
the fleet's logs, and a vehicle can run it on its own.
"""
