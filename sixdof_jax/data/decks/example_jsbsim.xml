<?xml version="1.0"?>
<!-- A small synthetic JSBSim aerodynamics section (not a real aircraft): what
     sixdof_jax/io/jsbsim.py reads, for docs/decks.md and tests/io/test_decks.py.
     Reference area, span and chord are the vehicle's S_m2, b_m, c_m of the case. -->
<aerodynamics>
  <axis name="DRAG">
    <function name="aero/coefficient/CD0">
      <description>Drag at zero lift, in Mach</description>
      <product>
        <property>aero/qbar-psf</property>
        <property>metrics/Sw-sqft</property>
        <table>
          <independentVar lookup="row">velocities/mach</independentVar>
          <tableData>
            0.0  0.020
            0.8  0.022
            1.0  0.045
            1.5  0.035
            3.0  0.030
          </tableData>
        </table>
      </product>
    </function>
    <function name="aero/coefficient/CDalpha">
      <description>Drag due to alpha, in alpha and Mach</description>
      <product>
        <property>aero/qbar-psf</property>
        <property>metrics/Sw-sqft</property>
        <table>
          <independentVar lookup="row">aero/alpha-deg</independentVar>
          <independentVar lookup="column">velocities/mach</independentVar>
          <tableData>
                    0.5     1.5     3.0
            -20.0   0.30    0.35    0.28
              0.0   0.00    0.00    0.00
             20.0   0.30    0.35    0.28
          </tableData>
        </table>
      </product>
    </function>
  </axis>
  <axis name="SIDE">
    <function name="aero/coefficient/CYb">
      <product>
        <property>aero/qbar-psf</property>
        <property>metrics/Sw-sqft</property>
        <property>aero/beta-rad</property>
        <value>-0.6</value>
      </product>
    </function>
  </axis>
  <axis name="LIFT">
    <function name="aero/coefficient/CLalpha">
      <product>
        <property>aero/qbar-psf</property>
        <property>metrics/Sw-sqft</property>
        <property>aero/alpha-rad</property>
        <table>
          <independentVar>velocities/mach</independentVar>
          <tableData>
            0.5  4.5
            1.5  3.9
            3.0  2.8
          </tableData>
        </table>
      </product>
    </function>
  </axis>
  <axis name="ROLL">
    <function name="aero/coefficient/Clp">
      <product>
        <property>aero/qbar-psf</property>
        <property>metrics/Sw-sqft</property>
        <property>metrics/bw-ft</property>
        <property>aero/bi2vel</property>
        <property>velocities/p-aero-rad_sec</property>
        <value>-0.4</value>
      </product>
    </function>
  </axis>
  <axis name="PITCH">
    <function name="aero/coefficient/Cmalpha">
      <product>
        <property>aero/qbar-psf</property>
        <property>metrics/Sw-sqft</property>
        <property>metrics/cbarw-ft</property>
        <property>aero/alpha-rad</property>
        <value>-0.5</value>
      </product>
    </function>
    <function name="aero/coefficient/Cmq">
      <product>
        <property>aero/qbar-psf</property>
        <property>metrics/Sw-sqft</property>
        <property>metrics/cbarw-ft</property>
        <property>aero/ci2vel</property>
        <property>velocities/q-aero-rad_sec</property>
        <value>-12.0</value>
      </product>
    </function>
  </axis>
  <axis name="YAW">
    <function name="aero/coefficient/Cnb">
      <product>
        <property>aero/qbar-psf</property>
        <property>metrics/Sw-sqft</property>
        <property>metrics/bw-ft</property>
        <property>aero/beta-rad</property>
        <value>0.1</value>
      </product>
    </function>
    <function name="aero/coefficient/Cnr">
      <product>
        <property>aero/qbar-psf</property>
        <property>metrics/Sw-sqft</property>
        <property>metrics/bw-ft</property>
        <property>aero/bi2vel</property>
        <property>velocities/r-aero-rad_sec</property>
        <value>-0.15</value>
      </product>
    </function>
  </axis>
</aerodynamics>
