"""The main window: a tab per view (Dataset browser, Label canvas; more views plug in with :meth:`MainWindow.add_view`)."""

from __future__ import annotations

from PySide6.QtWidgets import QMainWindow, QTabWidget, QWidget


class MainWindow(QMainWindow):
    """Mien's main window; views are tabs, added by name."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setWindowTitle("Mien")
        self._tabs = QTabWidget(self)
        self._tabs.setDocumentMode(True)
        self.setCentralWidget(self._tabs)
        self._views: dict[str, QWidget] = {}

    # -- views -------------------------------------------------------------------------------------------------
    def add_view(self, name: str, widget: QWidget) -> None:
        """Add ``widget`` as a view (a tab) called ``name``."""
        if name in self._views:
            raise ValueError(f"a view called {name!r} exists already")
        self._views[name] = widget
        self._tabs.addTab(widget, name)

    def view(self, name: str) -> QWidget:
        """The view called ``name``."""
        try:
            return self._views[name]
        except KeyError:
            raise KeyError(f"no view {name!r}; views: {', '.join(self._views)}") from None

    def view_names(self) -> list[str]:
        """Names of the views, in tab order."""
        return list(self._views)

    def show_view(self, name: str) -> None:
        """Bring the view called ``name`` to the front."""
        self._tabs.setCurrentWidget(self.view(name))

    def current_view_name(self) -> str:
        """Name of the view in front."""
        w = self._tabs.currentWidget()
        return next((n for n, v in self._views.items() if v is w), "")

    def prepare_screenshot(self) -> None:
        """Hook called just before ``--screenshot`` grabs the window (views fit their content)."""
        for w in self._views.values():
            hook = getattr(w, "prepare_screenshot", None)
            if callable(hook):
                hook()
