"""Kalman filtering of the encoder, tension-sensor and EM-tracker streams behind the
product's own estimator interface."""
