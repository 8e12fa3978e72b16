<?xml version="1.0" encoding="utf-8"?>
<!-- Three diffuse spheres on a ground sphere under a point light, in the style of Mitsuba 3's
     tutorial scenes: parameters with defaults, BSDFs defined once and referenced, spheres placed
     by center/radius and by to_world, an rgb and a uniform spectrum reflectance. -->
<scene version="3.0.0">
    <default name="spp" value="1"/>
    <default name="resx" value="64"/>
    <default name="resy" value="48"/>

    <integrator type="direct"/>

    <sensor type="perspective" id="camera">
        <string name="fov_axis" value="smaller"/>
        <float name="fov" value="35"/>
        <transform name="to_world">
            <lookat origin="0, 2, 7" target="0, 0.5, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="stratified">
            <integer name="sample_count" value="$spp"/>
            <boolean name="jitter" value="false"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$resx"/>
            <integer name="height" value="$resy"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <bsdf type="twosided" id="ground">
        <bsdf type="diffuse">
            <spectrum name="reflectance" value="0.6"/>
        </bsdf>
    </bsdf>
    <bsdf type="twosided" id="red">
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.8, 0.2, 0.15"/>
        </bsdf>
    </bsdf>

    <shape type="sphere" id="floor">
        <point name="center" x="0" y="-100" z="0"/>
        <float name="radius" value="100"/>
        <ref id="ground"/>
    </shape>
    <shape type="sphere" id="big">
        <transform name="to_world">
            <scale value="1.0"/>
            <translate x="-1.2" y="1.0" z="0"/>
        </transform>
        <ref id="red"/>
    </shape>
    <shape type="sphere" id="small">
        <transform name="to_world">
            <scale value="0.5"/>
            <rotate y="1" angle="30"/>
            <translate x="1.1" y="0.5" z="0.8"/>
        </transform>
        <bsdf type="twosided">
            <bsdf type="diffuse">
                <rgb name="reflectance" value="0.2, 0.4, 0.85"/>
            </bsdf>
        </bsdf>
    </shape>

    <emitter type="point">
        <point name="position" value="3, 5, 3"/>
        <rgb name="intensity" value="40"/>
    </emitter>
</scene>
