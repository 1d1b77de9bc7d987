# Two hosts on a lab network (addresses from the documentation range: put yours): the console
# and the planner on the workstation, the driver and the recorder on the computer wired to the
# CAN bus. Each host's Fast DDS profile:
#   python -m needle_planner.ros.deployment config/deploy/two_hosts.yaml robot -o robot.xml
# or start a node with it: scripts/run --hosts config/deploy/two_hosts.yaml --host robot driver
hosts:
  workstation:
    address: 192.0.2.1
    interface: eth0
    nodes: [planner, console]
  robot:
    address: 192.0.2.2
    interface: eth0
    nodes: [driver, needle_record]
