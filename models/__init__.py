"""Vehicle models: components, topologies and the backward (quasi-static) model.

Sign convention everywhere: power is positive in the direction of propulsion. Battery power
and current > 0 when discharging; machine torque > 0 when motoring, < 0 when generating;
wheel force > 0 when propelling.

Examples
--------
>>> import cycles, models
>>> veh = models.load_vehicle("prius")
>>> demand = veh.powertrain.demand(cycles.load("NEDC"))
>>> op = veh.powertrain.evaluate(demand[300], {"engine_power_W": [0.0, 10e3, 20e3]}, soc=0.6)
>>> op.fuel_rate_g_s.shape
(3,)
"""
from .backward import Trajectory, evaluate_trajectory
from .components.battery import Battery, ModulePack, TableBattery
from .components.chassis import Chassis, RoadLoad, road_load
from .components.electric_machine import DCMachine, ElectricMachine, MapMachine
from .components.engine import Engine
from .errors import CycleInfeasibleError, ModelError, VehicleDataError
from .topologies import Infeasible, Operation, reasons
from .vehicle import Vehicle, load_vehicle, vehicle_names

__all__ = ["Chassis", "RoadLoad", "road_load", "Engine", "ElectricMachine", "MapMachine", "DCMachine", "Battery",
           "TableBattery", "ModulePack", "Vehicle", "load_vehicle", "vehicle_names", "evaluate_trajectory",
           "Trajectory", "Operation", "Infeasible", "reasons", "ModelError", "VehicleDataError", "CycleInfeasibleError"]
