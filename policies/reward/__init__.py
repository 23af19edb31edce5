"""The language-conditioned reward model: R(trajectory, sentence) by routed cross-modal attention
(research chapter 6)."""
