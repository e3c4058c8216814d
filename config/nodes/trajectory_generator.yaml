# trajectory_generator: the deployment's overrides of its declared defaults: none.
# Every parameter, with its default, unit and range: docs/configuration.md.
trajectory_generator:
  ros__parameters: {}
