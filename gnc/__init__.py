"""Flight software: navigation, guidance, attitude control, control allocation, adaptation.

It sees only IMU data, its own vehicle knowledge and its own plant model; it never imports
``sim`` (flight software that peeks at the truth proves nothing).
"""
