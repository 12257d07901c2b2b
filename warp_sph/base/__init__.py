"""Floor 1 of the core: configuration (dtype, device), the Warp types, errors, the registry type, launching (CPU
threads, step plans) and the failure record. Imports nothing else of warp_sph."""
