"""The desktop app's Qt widgets, each a view of the Qt-free state (:mod:`relight_app.state`) that subscribes
to its change events: the central photo / relit view (:mod:`.frames`), the Relight dock
(:mod:`.lighting_panel`), the banner and status line (:mod:`.status`), plus the GL view's zoom area
(:mod:`.zoom`), File > Open Recent (:mod:`.recent`) and the file dialogs' filters (:mod:`.files`)."""
