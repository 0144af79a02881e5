"""relight's application layer: the ``relight`` command line (:mod:`relight_app.cli`) and the desktop app
``relight-app`` (:mod:`relight_app.gui`), with what they share: relit-image export
(:mod:`relight_app.export`), the maps of ``--save-maps`` (:mod:`relight_app.maps`) and the renderers
(:mod:`relight_app.render`)."""
