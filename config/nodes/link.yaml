# link: the deployment's overrides of its declared defaults: none (the launch sets the
# link's figures from its --link-* options). Every parameter: docs/configuration.md,
# the remapping scheme: docs/link.md.
link:
  ros__parameters: {}
