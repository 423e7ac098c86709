"""Section 5 of the paper made quantitative: the ultimate bound ``δ⁺`` of the lemma
(:mod:`.bound`), the maximum control error ``δ_N`` and the probability ``P`` of exceeding it
(:mod:`.max_error`), the worst-case error search (:mod:`.worst_case`), the prediction against
the Monte Carlo verdict over a protocol's models (:mod:`.prediction`), and its CLI,
``python -m src.analysis.section5`` (:mod:`.__main__`)."""
