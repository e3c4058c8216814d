# live_view: the deployment's overrides of its declared defaults, nothing else.
# Every parameter, with its default, unit and range: docs/configuration.md.
# How to open the view (Foxglove or Lichtblick, ws://localhost:8765): docs/live_view.md.
live_view:
  ros__parameters: {}
