"""coolgas.solver: exact event-driven dynamics of inelastic hard disks (or spheres) in a periodic box.

Public API (a contract; see docs/api.md)::

    from solver import Scene, Simulation
    scene = Scene(n_particles=10_000, packing_fraction=0.25, restitution=0.9, tc=1e-5, seed=3)
    sim = Simulation(scene)
    sim.equilibrate(100)
    sim.advance_to(0.5)

    spheres = Scene(n_particles=10_000, packing_fraction=0.25, restitution=0.9, dimension=3)

The solver knows nothing of MPI, netCDF or xarray: it returns numpy arrays and plain records.
"""

from solver.scene import Scene, contact_value, enskog_rate, haff_energy

__all__ = ["Scene", "Simulation", "InelasticCollapseError", "contact_value", "enskog_rate", "haff_energy"]


def __getattr__(name):  # lazy: importing Scene must not compile the engine
    if name in ("Simulation", "InelasticCollapseError"):
        from solver import simulation

        return getattr(simulation, name)
    raise AttributeError(name)
