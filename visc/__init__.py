"""The application: the ``visc`` entry (:mod:`visc.cli`) and the commands that orchestrate every
layer (:mod:`visc.commands`: ``visc demo``, ``visc sim``, ``visc router``, ``visc status``,
``visc store``, ``visc log`` and the ``visc train`` / ``visc eval`` groups). It may import any
package; none imports it.
"""
