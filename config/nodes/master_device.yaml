# master_device: the deployment's overrides of its declared defaults, nothing else.
# Every parameter, with its default, unit and range: docs/configuration.md.
# Start with: master_device --ros-args --params-file config/nodes/master_device.yaml
master_device:
  ros__parameters: {}
