"""The names of the figures ``pipeline.figures.make.FIGURES`` draws, without importing matplotlib:
the command line's parser lists them in its help (tests check the two agree)."""

FIGURE_NAMES = ("fig4", "fig5", "fig6", "fig7", "fig8", "fig9", "fig10", "fig11", "paper-scale",
                "convergence", "stability", "finite-size", "finite-size-disorder", "clamping",
                "design-map", "orthorhombic", "spring-laws", "polydispersity", "fig6-strong",
                "coupling")
