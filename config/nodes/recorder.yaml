# recorder: the deployment's overrides of its declared defaults, nothing else.
# Every parameter, with its default, unit and range: docs/configuration.md.
# The launch script sets `output` from --out.
recorder:
  ros__parameters: {}
