"""Closed-loop evaluation: ``python evaluate.py robot=furuta controller=eic trajectory=composite_sine``
(installed: ``gpbal-evaluate``)."""

from gpbal.cli import evaluate

if __name__ == "__main__":
    evaluate()
