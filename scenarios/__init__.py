"""Shipped data: robot files (``scenarios/robots``) and anatomy phantoms
(``scenarios/phantoms``), installed with the package."""
