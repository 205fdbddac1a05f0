"""Estimators for the constants of the paper's analysis (Lemma 1, Lemma 2, Appendix I-A, Theorem 1)."""
