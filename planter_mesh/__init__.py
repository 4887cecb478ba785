"""planter-mesh: Gaussian profile -> watertight duckbill planter STL."""
