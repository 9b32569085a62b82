<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>intarder_ros</name>
  <version>0.1.0</version>
  <description>Truck-bus emulation around a ZF-Intarder hydrodynamic retarder for HIL and SIL testing of retarder ECUs: retarder, cooling, vehicle and EST42 controller models, SAE J1939 CAN gateway, scenario harness, bags and analyses.</description>
  <maintainer email="maintainers@intarder-ros.invalid">intarder_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-can</exec_depend>
  <exec_depend>python3-cantools-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-can-j1939-pip</exec_depend>
  <exec_depend>python3-can-remote-pip</exec_depend>
  <!-- intarder sweep: tables, designs, plots, Dask -->
  <exec_depend>python3-pandas</exec_depend>
  <exec_depend>python3-pyarrow-pip</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <exec_depend>python3-salib-pip</exec_depend>
  <!-- live_view: Foxglove WebSocket server -->
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>
  <exec_depend>python3-websockets</exec_depend>
  <!-- FMI (doc/fmi.md): intarder fmu build packs with pythonfmu, the fmu_node steps FMUs with fmpy -->
  <exec_depend>python3-pythonfmu-pip</exec_depend>
  <exec_depend>python3-fmpy-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
