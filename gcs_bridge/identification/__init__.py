"""System identification of the vehicle model from flight logs (issue 11): the manoeuvres to fly, the
step log they leave, the linear-in-parameters least squares for added mass, damping and restoring terms,
validation by simulation on held-out data, the new vehicle file and the report.

Pure except `report` (which writes the Markdown report and its figures); the shells are
`gcs_bridge.excite` (flies the manoeuvres as a GCS) and `gcs-bridge identify` in `gcs_bridge.cli`.
"""
