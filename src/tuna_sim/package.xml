<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tuna_sim</name>
  <version>0.1.0</version>
  <description>Kane-method dynamics simulator of the electromagnetically driven tuna robot fish.</description>
  <maintainer email="tuna@example.com">tuna maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>tuna_msgs</exec_depend>
  <exec_depend>tuna_common</exec_depend>
  <exec_depend>tuna_joint_control</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>

  <exec_depend>tuna_cpg</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>python3-sympy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-optuna</exec_depend>
  <exec_depend>python3-sqlalchemy</exec_depend>
  <!-- The optional Ray executor (tuna_sim/executors.py; requirements-ray.txt): only with
       TUNA_WITH_RAY=1 in the environment of rosdep. -->
  <exec_depend condition="$TUNA_WITH_RAY == 1">python3-ray-pip</exec_depend>
  
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
