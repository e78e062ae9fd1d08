"""The world: Mars, the lander's rigid-body dynamics, engines and failures, the IMU, the
closed-loop run and the studies. It may import everything; nothing imports it but tests."""
