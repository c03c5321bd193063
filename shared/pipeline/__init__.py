"""Running the services together on one machine (``fsnet up``): child-process supervision."""
