"""The implausible-fit banner: a non-modal message line above the photo, shown while the solved face's
landmark fit is implausible (:attr:`relight_app.state.viewer.ViewerState.fit_warnings`, from
:func:`solver.fit.fit_plausibility`: an upside-down or mirrored face, landmarks that fit no face, a pose
beyond the model's range, a face out of scale with the photo) -- the app's counterpart of ``relight``'s
warning. It subscribes to the state's ``image`` and ``solve`` events and holds no math."""

from __future__ import annotations

from PySide6.QtGui import QColor, QPalette
from PySide6.QtWidgets import QFrame, QHBoxLayout, QLabel

from relight_app.state.viewer import ViewerState

__all__ = ["FitBanner"]


class FitBanner(QFrame):
    """Shown when the current decomposition's fit is implausible; hidden otherwise (and for a new photo)."""

    def __init__(self, state: ViewerState, parent=None):
        super().__init__(parent)
        self.state = state
        self.setObjectName("fit-banner")
        self.setFrameShape(QFrame.Shape.StyledPanel)
        self.setAutoFillBackground(True)
        pal = self.palette()
        pal.setColor(QPalette.ColorRole.Window, QColor(255, 222, 210))
        pal.setColor(QPalette.ColorRole.WindowText, QColor(70, 10, 0))
        self.setPalette(pal)
        self.label = QLabel()
        self.label.setWordWrap(True)
        lay = QHBoxLayout(self)
        lay.setContentsMargins(8, 4, 8, 4)
        lay.addWidget(self.label, 1)
        self.hide()
        for name in ("image", "solve"):
            getattr(state.events, name).connect(self.update_fit)
        self.update_fit()

    def text(self) -> str:
        """The message shown, or "" while hidden."""
        return self.label.text() if self.isVisibleTo(self.parentWidget()) else ""

    def update_fit(self) -> None:
        st = self.state
        problems = st.fit_warnings if st.decomposition is not None else []
        if not problems:
            self.hide()
            return
        self.label.setText("This face fit looks implausible: " + "; ".join(problems) + ". The relit photo may be "
                           "wrong: check the landmarks (View \u25b8 Original) and drag them onto the face.")
        self.show()
