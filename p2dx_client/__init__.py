"""A client of ``p2dx serve`` over Zenoh: one robot's state, status, motors, navigation goals
and teleop, and the robots alive on the network.

    with Robot("p2dx", connect=["tcp/127.0.0.1:7447"]) as robot:
        goal = robot.goto((2.0, 1.5))
        print(goal.wait().outcome)

It imports only ``p2dx_interface`` (the key names and payload models the service shares).
"""

from p2dx_client.errors import BadReply, ClientError, NoReply, Refused
from p2dx_client.goal import GoalHandle
from p2dx_client.robot import Robot, Target, goal_request, robots
from p2dx_client.session import DEFAULT_CONNECT, client_config, open_client
from p2dx_client.stream import Stream

__all__ = [
    "Robot", "GoalHandle", "Stream", "Target", "robots", "goal_request",
    "open_client", "client_config", "DEFAULT_CONNECT",
    "ClientError", "NoReply", "Refused", "BadReply",
]
