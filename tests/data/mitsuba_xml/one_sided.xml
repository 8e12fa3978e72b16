<?xml version="1.0" encoding="utf-8"?>
<!-- Mitsuba's plain diffuse is one-sided: the camera and a point light sit inside a large sphere
     whose inside therefore reflects nothing, around a small two-sided ball, and a sphere without a
     BSDF takes Mitsuba's default (a one-sided diffuse of reflectance 0.5). -->
<scene version="3.0.0">
    <integrator type="direct"/>

    <sensor type="perspective">
        <float name="fov" value="70"/>
        <transform name="to_world">
            <lookat origin="0, 0, 0" target="0.3, -0.2, -1" up="0, 1, 0"/>
        </transform>
        <sampler type="stratified">
            <integer name="sample_count" value="1"/>
            <boolean name="jitter" value="false"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="64"/>
            <integer name="height" value="48"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <shape type="sphere">
        <float name="radius" value="10"/>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.7, 0.7, 0.65"/>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="1" y="-1" z="-4.5"/>
        <float name="radius" value="1.2"/>
        <bsdf type="twosided">
            <bsdf type="diffuse">
                <rgb name="reflectance" value="0.2, 0.45, 0.8"/>
            </bsdf>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="-1.5" y="-0.5" z="-5"/>
        <float name="radius" value="0.8"/>
    </shape>

    <emitter type="point">
        <point name="position" value="-2, 3, -1"/>
        <rgb name="intensity" value="60"/>
    </emitter>
</scene>
