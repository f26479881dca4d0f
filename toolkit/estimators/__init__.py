"""Attitude estimators: closed-form steady state, SSKF, EKF, low-pass filter. Never import the simulator."""
