# bilateral_controller: the deployment's overrides of its declared defaults, nothing else.
# Every parameter, with its default, unit and range: docs/configuration.md.
bilateral_controller:
  ros__parameters: {}
