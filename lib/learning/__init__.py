"""The learning layer: training (:mod:`lib.learning.train`) and offline evaluation
(:mod:`lib.learning.evaluate`) of the models of :mod:`lib.models` on drive logs of :mod:`lib.data`."""
