"""mmhub: an open data and training hub for multimodal robot learning."""

__version__ = "0.1.0"
