"""Figures (matplotlib, PNG): the paper's from core results (``plots``), and from bags
(``bag_figures``)."""
