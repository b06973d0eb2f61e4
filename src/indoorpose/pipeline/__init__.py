"""The per-frame pipelines: marker tracking between keyframes (``marker_tracker``), a source tracked into its sinks
(``track``), and many images or rig frames as chunks of tasks (``batch``). The modules are imported on use: this
package imports none."""
